"""From an input file to mesh files and their statistics: ``mesh_file(input, outputs, options)``.

The one path the CLI (``bccmesh mesh``) and the service's job function (``worker.tasks``) both
run, so that their files, their statistics and their progress reports are the same:

    reading -> the core's stages (refine, conform, smooth ...) -> writing -> statistics

``progress(stage, fraction)`` is called at the start and at the end (fraction 1.0) of every
stage, and the core's own reports in between; returning False cancels (``mesher.Canceled``).
Every file is written under a temporary name beside its target and renamed when complete.

``outputs`` is a list of things to write once the mesh exists: :class:`MeshOutput` (a mesh
file, through ``mesher.io.writers``) or any object with ``write(mesh, progress) -> list[Path]``
(``progress(fraction)`` of that output, which it may call); the statistics JSON is written
last, so that it carries the write timings.
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Optional, Protocol, Sequence

from .errors import Canceled, InputError
from .options import MeshOptions

#: The stages this module reports around the core's (which name their own).
READING, WRITING, STATISTICS = "reading", "writing", "statistics"

EMPTY_MESH = ("the mesh is empty: no part of the object lies inside the box (or the inside rule "
              "selects no voxel)")


class Output(Protocol):
    def write(self, mesh, progress: Callable[[float], None]) -> list[Path]:
        """Writes the output; returns the files written."""


@dataclass(frozen=True)
class MeshOutput:
    """A mesh file: ``path`` and the writer ``format`` (None: from the extension). A writer may
    write more than one file (vtu: the tets and ``<name>_patches.vtu``)."""

    path: Path
    format: Optional[str] = None

    def write(self, mesh, progress: Callable[[float], None] | None = None) -> list[Path]:
        from .io.writers import write_mesh

        return write_mesh(mesh, Path(self.path), self.format, progress=progress)


@dataclass
class MeshRun:
    """What :func:`mesh_file` made: the mesh, the files its outputs wrote, the statistics
    (None when not asked for) and the seconds of every stage."""

    mesh: object
    files: list[Path] = field(default_factory=list)
    stats: Optional[dict] = None

    @property
    def timings_s(self) -> dict:
        return self.mesh.timings_s


def _reporter(progress):
    def report(stage: str, fraction: float) -> None:
        if progress is not None and progress(stage, fraction) is False:
            raise Canceled("canceled")
    return report


def mesh_file(input_path, outputs: Sequence[Output], options: MeshOptions | dict | None = None, *,
              stats_path: Optional[Path] = None, source: Optional[str] = None,
              max_voxels: Optional[int] = None, progress=None) -> MeshRun:
    """Reads ``input_path`` (a volume or a CSG ``.json``), meshes it, writes every output and,
    with ``stats_path``, the statistics JSON (strict JSON: NaN and infinity become null).
    ``source`` is the input's name in errors and statistics (default: the file's own name; the
    service passes the name the file was uploaded as). Raises ``InputError`` for an empty mesh."""
    from .api import generate
    from .io import load_domain
    from .stats import compute_stats

    report = _reporter(progress)
    report(READING, 0.0)
    t0 = time.perf_counter()
    domain = load_domain(input_path, options, max_voxels=max_voxels, source=source)
    t_read = time.perf_counter() - t0
    report(READING, 1.0)

    mesh = generate(domain, options, progress=progress)
    mesh.timings_s = {"read": t_read, **mesh.timings_s}
    if len(mesh.tets) == 0:
        raise InputError(EMPTY_MESH, source=source or Path(input_path).name)

    run = MeshRun(mesh)
    report(WRITING, 0.0)
    t0 = time.perf_counter()
    n = len(outputs)
    for i, out in enumerate(outputs):
        # one step per output, and within it what the writer tells (vtu: bytes compressed)
        run.files.extend(out.write(mesh, lambda f, i=i: report(WRITING, (i + min(f, 1.0)) / n)))
        report(WRITING, (i + 1) / n)
    mesh.timings_s["write"] = time.perf_counter() - t0

    if stats_path is not None:
        report(STATISTICS, 0.0)
        run.stats = finite(compute_stats(mesh, options, getattr(domain, "info", None)))
        write_json(Path(stats_path), run.stats)
        report(STATISTICS, 1.0)
    return run


def write_json(path: Path, data: dict) -> None:
    """Strict JSON (no NaN/Infinity: what every client parses), through a temporary name."""
    from .atomic import atomic_path

    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(finite(data), indent=1, allow_nan=False) + "\n")


def finite(x):
    """``x`` with NaN/Infinity (e.g. the quality of an empty region) as None, numpy scalars and
    arrays as Python numbers and lists."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [finite(v) for v in x]
    if hasattr(x, "item") and hasattr(x, "dtype") and getattr(x, "ndim", 1) == 0:
        return finite(x.item())
    if hasattr(x, "tolist"):
        return finite(x.tolist())
    return x


__all__ = ["READING", "WRITING", "STATISTICS", "EMPTY_MESH", "MeshOutput", "MeshRun", "Output",
           "mesh_file", "write_json", "finite"]
