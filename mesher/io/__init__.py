"""Reading inputs: voxel volumes in the formats labs use (``mesher.io.readers``, one module per
format) and CSG specs (``.json``), turned into a meshable ``Domain``.

Safety: every reader parses the header first; the header's voxel count is
checked against ``max_voxels`` and its byte count against the file before any voxel data are
read or allocated; compressed streams are inflated with a cap; ``.npy``/``.npz`` are never
unpickled. Every refusal is an :class:`~mesher.errors.InputError` (or ``LimitError``) naming the
file and the field.
"""
from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Optional

import numpy as np

from ..errors import InputError, LimitError, MesherError
from ..options import MeshOptions, validate_options
from .readers import ReadContext, reader_for
from .readers._base import check_data_size, check_header
from .volume import Volume, check_rule_applies, choose_rule, rule_mask

__all__ = ["DEFAULT_MAX_VOXELS", "MAX_CSG_BYTES", "Volume", "read_volume", "peek_volume",
           "load_domain", "volume_domain", "choose_rule", "check_rule_applies", "rule_mask"]

#: Largest volume read by default: 2**28 voxels (e.g. 645^3; a 400^3 scan is 2**26). The service
#: passes its own BCCMESH_MAX_VOXELS setting as ``max_voxels``.
DEFAULT_MAX_VOXELS = 1 << 28

#: Largest CSG spec file (a pack of 10^6 spheres is about 60 MB of JSON).
MAX_CSG_BYTES = 128 << 20


def _context(path, options, max_voxels, source=None) -> tuple[Path, ReadContext]:
    path = Path(path)
    source = source or path.name
    if not path.is_file():
        raise InputError("no such file", field="path", source=source)
    mv = DEFAULT_MAX_VOXELS if max_voxels is None else int(max_voxels)
    return path, ReadContext(validate_options(options), source, mv)


def _guarded(fn, reader, ctx: ReadContext, part: str):
    """Run a reader step. Parsers of third-party libraries raise many kinds of exceptions on
    corrupt files (struct.error, KeyError, ZeroDivisionError ...); every one of them is the
    file's fault and becomes a one-line InputError naming the file, never a traceback."""
    try:
        return fn()
    except LimitError as e:
        if e.source:
            raise
        raise LimitError(e.detail, limit=e.limit, value=e.value, field=e.field,
                         source=ctx.source) from None
    except InputError as e:
        if e.source:
            raise
        raise InputError(e.detail, field=e.field, source=ctx.source) from None
    except MesherError:
        raise
    except MemoryError:
        raise LimitError("not enough memory to read the volume", limit="memory", value=0,
                         field=part, source=ctx.source) from None
    except RecursionError:
        raise InputError(f"not a readable {reader.name} file (nested too deeply)", field=part,
                         source=ctx.source) from None
    except Exception as e:  # noqa: BLE001 - see above
        text = (str(e).splitlines() or [""])[0].strip()[:160]
        detail = f"{type(e).__name__}: {text}" if text else type(e).__name__
        raise InputError(f"not a readable {reader.name} file ({detail})", field=part,
                         source=ctx.source) from None


def _peek(path, ctx: ReadContext):
    reader = reader_for(path, ctx.source)
    h = _guarded(lambda: reader.peek(path, ctx), reader, ctx, "header")
    check_header(h, ctx.source, ctx.max_voxels)
    check_data_size(h, ctx.source)
    return reader, h


def peek_volume(path, options=None, *, max_voxels: Optional[int] = None
                ) -> tuple[tuple[int, int, int], np.dtype]:
    """(shape (Z, Y, X), dtype) from the file's header only; raises what :func:`read_volume`
    would raise before reading data (unknown format, bad header, too many voxels, a file shorter
    than its header promises, an unsupported dtype)."""
    path, ctx = _context(path, options, max_voxels)
    _, h = _peek(path, ctx)
    return h.shape, np.dtype(h.dtype).newbyteorder("=")


def _first_given(option, header, default: float) -> tuple[tuple[float, float, float], str]:
    """The option when given, else the file header's value, else the default on every axis;
    with where it came from."""
    if option is not None:
        return tuple(float(v) for v in option), "options"
    if header is not None:
        return tuple(float(v) for v in header), "header"
    return (default, default, default), "default"


def read_volume(path, options=None, *, max_voxels: Optional[int] = None,
                source: Optional[str] = None) -> Volume:
    """The volume in a file: array [z, y, x] (native byte order), spacing and origin (x, y, z).
    Spacing/origin: the ``spacing``/``origin`` options when given, else the file header's, else
    1 and 0. A header's rotation or flip is ``info["world"]`` (with option ``space scanner``,
    the default), the map ``mesher.domain.WorldTransform`` applies to the mesh. ``source``: the
    file's name in errors and ``info`` (default: its own name)."""
    path, ctx = _context(path, options, max_voxels, source)
    reader, h = _peek(path, ctx)
    a = _guarded(lambda: reader.read(path, ctx, h), reader, ctx, "data")
    if tuple(a.shape) != tuple(h.shape):  # a reader bug, not a user error; never mesh it
        raise InputError(f"read shape {a.shape} differs from the header's {h.shape}",
                         field="data", source=ctx.source)
    o = ctx.options
    info = {"source": ctx.source, "format": reader.name, "shape": list(h.shape),
            "dtype": a.dtype.name, **h.info}
    spacing, info["spacing_from"] = _first_given(o.spacing, h.spacing, 1.0)
    origin, info["origin_from"] = _first_given(o.origin, h.origin, 0.0)
    if min(spacing) <= 0 or not all(np.isfinite(spacing)) or not all(np.isfinite(origin)):
        raise InputError(f"spacing {spacing} / origin {origin} must be finite, spacing > 0",
                         field="spacing", source=ctx.source)
    info["spacing"], info["origin"] = list(spacing), list(origin)
    _world(h, o, spacing, origin, info, ctx.source)
    return Volume(a, spacing, origin, info)  # type: ignore[arg-type]


#: a header direction this close to the identity is none (float32 affines are not exact)
DIRECTION_ATOL = 1e-6


def _world(h, o: MeshOptions, spacing, origin, info: dict, source: str) -> None:
    """Records in ``info["world"]`` the map of the mesh into the file's world space (option
    ``space scanner``): the header's direction, about the first voxel's centre."""
    if h.direction is None:
        return
    d = np.asarray(h.direction, dtype=np.float64).reshape(3, 3)
    if np.allclose(d, np.eye(3), rtol=0.0, atol=DIRECTION_ATOL):
        return
    if o.space == "voxel":
        info["world_not_applied"] = d.tolist()
        return
    det = float(np.linalg.det(d))
    if not np.isfinite(det) or abs(det) < DIRECTION_ATOL:
        raise InputError(f"the header's orientation is singular (determinant {det:.3g}): give "
                         "space voxel to mesh in the array's axes", field="space", source=source)
    pivot = np.asarray(origin, dtype=np.float64) + 0.5 * np.asarray(spacing, dtype=np.float64)
    info["world"] = {"direction": d.tolist(), "pivot": pivot.tolist()}


def volume_domain(vol: Volume, options=None, *, source: Optional[str] = None, own: bool = False):
    """A ``VoxelDomain`` from a volume: preprocessing (crop, Gaussian), inside rule, islands.
    With ``own`` the volume's array may be changed in place."""
    from ..preprocess import preprocess

    o = validate_options(options)
    source = source or vol.info.get("source")
    vol, rule, mask = preprocess(vol, o, source, own=own)
    del mask
    from ..domain import InsideRule, VoxelDomain, WorldTransform
    try:
        domain = VoxelDomain(np.ascontiguousarray(vol.array), spacing=vol.spacing,
                             origin=vol.origin, rule=InsideRule(**rule), threads=o.threads,
                             world=WorldTransform.from_info(vol.info.get("world")))
    except InputError as e:
        raise InputError(e.detail, field=e.field, source=source) from None
    for k, v in vol.info.items():  # the domain's own entries (shape after crop, rule) win
        domain.info.setdefault(k, v)
    return domain


def load_csg(path, source: str, threads: int = 0):
    from ..domain import CsgDomain

    size = os.path.getsize(path)
    if size > MAX_CSG_BYTES:
        raise LimitError(f"the CSG spec has {size} bytes, more than {MAX_CSG_BYTES}",
                         limit="max_csg_bytes", value=size, field="spec", source=source)
    try:
        text = Path(path).read_text(encoding="utf-8")
        spec = json.loads(text)
    except UnicodeDecodeError:
        raise InputError("not UTF-8 text", field="spec", source=source) from None
    except json.JSONDecodeError as e:
        raise InputError(f"not valid JSON: {e.msg} at line {e.lineno} column {e.colno}",
                         field="spec", source=source) from None
    domain_class = CsgDomain
    if isinstance(spec, dict) and "materials" in spec:  # objects in priority order (docs/labels.md)
        from ..csg_materials import CsgMaterialsDomain as domain_class
    try:
        domain = domain_class(spec, threads=threads)
    except InputError as e:
        raise InputError(e.detail, field=e.field, source=source) from None
    domain.info.setdefault("source", source)
    return domain


def load_domain(path, options=None, *, max_voxels: Optional[int] = None,
                source: Optional[str] = None):
    """The domain in a file: ``.json`` is a CSG spec (``mesher.csg``), anything else a volume
    read by :func:`read_volume` with its inside rule and preprocessing applied. ``source``: the
    file's name in errors and ``info`` (the service passes the name it was uploaded as)."""
    p = Path(path)
    o = validate_options(options)
    source = source or p.name
    if p.name.lower().endswith(".json"):
        if not p.is_file():
            raise InputError("no such file", field="path", source=source)
        return load_csg(p, source, threads=o.threads)
    vol = read_volume(p, o, max_voxels=max_voxels, source=source)
    if o.labelled:  # every label a region (docs/labels.md)
        from ..labels import label_domain
        return label_domain(vol, o, source=source)
    return volume_domain(vol, o, source=source, own=True)
