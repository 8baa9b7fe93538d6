"""The options of the C++ core, declared once: name, type, default, bounds and help text.

Both sides are made from this table (docs/architecture.md, "One declaration per option"):

* ``mesher.options.MeshOptions`` builds its core fields from it (pydantic ``Field`` with the
  same default, bounds and description), so the service validates options without the core;
* CMake runs this file at build time (``python mesher/option_table.py OUT.hpp``) to write the
  core's ``options_table.hpp``: the enums of the choice options and the X-macro
  ``BCC_CORE_OPTIONS`` that expands into the fields of ``bcc::MeshOptions``, the binding's
  dict parser and ``_core.option_table()``.

The file needs the standard library only, because the build runs it in pip's isolated build
environment, where neither pydantic nor the package is importable.

``default`` is the Python default; ``None`` means "derived from the input" (``mesher.sizing``)
or "off", and the core then holds 0. Bounds are pydantic's ``gt``/``ge``/``lt``/``le``.
"""
from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from typing import Optional, Union

Number = Union[int, float]


@dataclass(frozen=True)
class CoreOption:
    name: str
    kind: str  # "real" (double), "int" (int), "count" (int64_t) or "choice" (an enum)
    default: Union[Number, str, None]
    help: str
    gt: Optional[Number] = None
    ge: Optional[Number] = None
    lt: Optional[Number] = None
    le: Optional[Number] = None
    choices: tuple[str, ...] = ()
    length: bool = False  # a length, in the input's unit (mapped into the core's, docs/design.md §6)
    # a choice that Python also takes as "all" or a list of labels: a labelled volume's materials
    # (docs/labels.md), which mesher.labels passes to the core's labelled pipeline instead
    labels: bool = False


CORE_OPTIONS: tuple[CoreOption, ...] = (
    # --- sizing (paper §3.2, §4) -----------------------------------------------------------
    CoreOption("h_max", "real", None, gt=0, length=True, help=(
        "Edge a of the initial BCC cell = largest tet diameter. "
        "Default: 8 voxels for volumes, 1/8 of the box's largest extent for CSG.")),
    CoreOption("h_min", "real", None, gt=0, length=True, help=(
        "Smallest tet diameter refinement may reach. "
        "Default: 1 voxel for volumes, h_max/8 for CSG.")),
    CoreOption("h_surface", "real", None, gt=0, length=True, help=(
        "Target diameter of surface-crossing tets. Default: h_min.")),
    CoreOption("grading", "real", 1.0, ge=0, help=(
        "How fast the target diameter grows with distance d from the "
        "surface: h(d) = h_surface + grading * d (the 2:1 rule bounds it further; 0: "
        "h_surface everywhere).")),
    CoreOption("roughness", "real", None, gt=0, help=(
        "Refine a surface tet while its local surface roughness sigma "
        "exceeds roughness * its diameter (paper §4). Off by default.")),
    CoreOption("roughness_voxel", "real", None, gt=0, length=True, help=(
        "Voxel size v of the roughness sample. Default: the scan's "
        "voxel size, h_min/4 for CSG.")),
    # --- lattice, conformity, smoothing (paper §3.1, §3.3, §3.4) ----------------------------
    CoreOption("orientation", "choice", "aligned", choices=("aligned", "rotated"), help=(
        "BCC lattice parallel to the box, or turned 45 degrees about y "
        "so that only the two y faces need splitting (paper §3.1).")),
    CoreOption("material", "choice", "inside", choices=("inside", "outside", "both"), labels=True, help=(
        "Keep the object, its complement in the box, or both as two "
        "regions sharing the interface; or, for a labelled volume (integer labels), all: every "
        "label a region, or a list of labels (A,B,...): those labels' regions (docs/labels.md).")),
    CoreOption("shift_quality", "real", 0.2, gt=0, lt=0.9, help=(
        "Pass 1 shifts a node onto the surface only if no "
        "incident tet falls below this q, or below half of it where splitting would leave the "
        "node's tets more than twice as bad (onto a box plane: at any q above 0.001 where "
        "splitting would leave them more than twice as bad) (above 0: q = 0 is a flat or "
        "inverted tet).")),
    CoreOption("smooth_iterations", "int", 4, ge=0, le=100, help="Smoothing sweeps (0 = none)."),
    CoreOption("smooth_exponent", "real", 3.0, ge=1, le=10, help="m in P = sum 1/q^m."),
    CoreOption("threads", "int", 0, ge=0, le=256, help="Threads of the core; 0 = all cores."),
    # --- limits -----------------------------------------------------------------------------
    CoreOption("max_tets", "count", None, ge=1, help="Refuse when the estimate exceeds this."),
)

BY_NAME = {o.name: o for o in CORE_OPTIONS}


def core_names() -> tuple[str, ...]:
    """The keys of the core's options dict (``MeshOptions.core_dict``)."""
    return tuple(o.name for o in CORE_OPTIONS)


def length_names() -> tuple[str, ...]:
    """The core options that are lengths (core/pipeline/core_frame.cpp maps the same ones)."""
    return tuple(o.name for o in CORE_OPTIONS if o.length)


# --- the C++ header ---------------------------------------------------------------------------

_CPP_TYPE = {"real": "double", "int": "int", "count": "int64_t"}


def enum_name(option: CoreOption) -> str:
    """The C++ enum of a choice option: ``orientation`` -> ``Orientation``."""
    return "".join(p.capitalize() for p in option.name.split("_"))


def _enumerator(choice: str) -> str:
    return "".join(p.capitalize() for p in choice.split("_"))


def _cpp_number(x: Optional[Number], unbounded: str) -> str:
    if x is None:
        return unbounded
    return repr(float(x)) if not math.isinf(x) else unbounded


def _cpp_string(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _row(o: CoreOption) -> str:
    if o.kind == "choice":
        ctype = f"bcc::{enum_name(o)}"
        default = f"{ctype}::{_enumerator(o.default)}"
    else:
        ctype = _CPP_TYPE[o.kind]
        default = "0" if o.default is None else repr(o.default)
    lo, lo_open = (o.gt, "true") if o.gt is not None else (o.ge, "false")
    hi, hi_open = (o.lt, "true") if o.lt is not None else (o.le, "false")
    return (f"  X({o.name}, {o.kind.upper()}, {ctype}, {default}, "
            f"{_cpp_number(lo, '-HUGE_VAL')}, {lo_open}, {_cpp_number(hi, 'HUGE_VAL')}, {hi_open}, "
            f"{_cpp_string(','.join(o.choices))}, {_cpp_string(o.help)})")


def cpp_header() -> str:
    """The text of the generated ``options_table.hpp``."""
    enums = []
    for o in CORE_OPTIONS:
        if o.kind == "choice":
            values = ", ".join(f"{_enumerator(c)} = {i}" for i, c in enumerate(o.choices))
            enums.append(f"enum class {enum_name(o)} : int {{ {values} }};")
    rows = " \\\n".join(_row(o) for o in CORE_OPTIONS)
    return f"""\
// Generated by mesher/option_table.py at build time: edit that table, not this file.
// X(name, KIND, C++ type, default, lower bound, lower bound excluded, upper bound,
//   upper bound excluded, choices (comma-separated), help); default 0 = unset (derived or off).
#pragma once
#include <cmath>
#include <cstdint>

namespace bcc {{
{chr(10).join(enums)}
}}  // namespace bcc

#define BCC_CORE_OPTIONS(X) \\
{rows}
"""


def write_header(path: str) -> None:
    """Writes the header, leaving the file (and its timestamp) alone when it is unchanged."""
    text = cpp_header()
    try:
        with open(path, encoding="utf-8") as f:
            if f.read() == text:
                return
    except FileNotFoundError:
        pass
    with open(path, "w", encoding="utf-8") as f:
        f.write(text)


if __name__ == "__main__":
    write_header(sys.argv[1])
