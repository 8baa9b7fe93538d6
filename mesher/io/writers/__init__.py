"""Mesh writers: one module per format behind one registry (like meshio's ``register_format``).
The registry is the one list of output formats: the CLI's ``--format``, the service's downloads
and the documentation's tables follow it.

``write_mesh(mesh, path, format=None, progress=None, options=None)`` picks the writer from
``format`` or the file extension. Every writer writes to a temporary name beside the target and
renames it, so that a reader never sees half a file. A writer whose file takes long may tell how
far it is with :class:`WriteProgress` (``progress(fraction)`` of ``write_mesh``); the others need
not. The options that change how a file is written (``ascii``, ``patch_types``) are fields of
``MeshOptions`` like every other option, so that the CLI and the HTTP ``options`` carry them; a
writer reads them from ``options``, or from the options the mesh was generated with. A ``.zip``
target of a format of several files (``Writer.bundled``: foam's case folder, xdmf's four files)
is one zip of them.
"""
from __future__ import annotations

import os
import tempfile
from contextvars import ContextVar
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from ...atomic import atomic_path
from ...errors import InputError


@dataclass(frozen=True)
class Writer:
    name: str
    extensions: tuple[str, ...]
    write: Callable  # write(mesh, path: Path, options) -> list[Path] of the files written
    description: str
    folder: bool = False  # writes a folder (a case), not a file
    solver: str = ""      # who reads it
    command: str = ""     # how that solver opens it

    @property
    def bundled(self) -> bool:
        """Downloaded as one zip (a folder, or files that refer to each other by name)."""
        return self.folder or self.name == "xdmf"

    def download_name(self, stem: str) -> str:
        """The name of the one file a client downloads: the format's own extension, the format
        named before it where the extension is shared (``msh22`` is a ``.msh`` that meshio and
        Gmsh read as such), or a zip."""
        if self.bundled:
            return f"{stem}-{self.name}.zip"
        ext = self.extensions[0] if self.extensions else f".{self.name}"
        if ext != f".{self.name}":
            return f"{stem}-{self.name}{ext}"
        return f"{stem}{ext}"


_WRITERS: dict[str, Writer] = {}


def register_writer(name: str, extensions: tuple[str, ...], write: Callable, description: str,
                    **kw) -> None:
    _WRITERS[name] = Writer(name, extensions, write, description, **kw)


def writer_options(mesh, options=None, check_patches: bool = False) -> dict:
    """The output fields of the options (``ascii``, ``patch_types``): from ``options`` (a
    MeshOptions or a dict), else from the options the mesh was generated with, else defaults."""
    from ...options import MeshOptions, validate_options

    if options is None:
        options = (getattr(mesh, "info", None) or {}).get("resolved_options") or {}
    if isinstance(options, dict):
        options = validate_options({k: v for k, v in options.items()
                                    if k in MeshOptions.model_fields})
    types = dict(options.patch_types or {})
    unknown = sorted(set(types) - set((getattr(mesh, "patch_names", None) or {}).values()))
    if check_patches and unknown:  # a typo would silently keep the default type
        raise InputError(f"no patch named {', '.join(map(repr, unknown))}; the mesh's patches are "
                         f"{', '.join(sorted(mesh.patch_names.values()))}", field="patch_types")
    return {"ascii": bool(options.ascii), "patch_types": types}


def writers() -> dict[str, Writer]:
    return dict(_WRITERS)


def format_for(path: str | os.PathLike, format: str | None = None) -> str:
    """The writer name for a format name or, when None, for the file's extension."""
    if format is not None:
        if format not in _WRITERS:
            raise InputError(f"unknown format {format!r}; use one of {', '.join(_WRITERS)}",
                             field="format")
        return format
    name = Path(path).name.lower()
    for w in _WRITERS.values():
        if any(name.endswith(ext) for ext in w.extensions):
            return w.name
    raise InputError(f"cannot tell the format from the extension of {Path(path).name!r}; "
                     f"give one of {', '.join(_WRITERS)}", field="format")


_PROGRESS: ContextVar[Callable[[float], object] | None] = ContextVar("write_progress", default=None)


def write_mesh(mesh, path: str | os.PathLike, format: str | None = None,
               progress: Callable[[float], object] | None = None, options=None) -> list[Path]:
    """Writes ``mesh`` to ``path``; returns the files written (vtu also writes the patches,
    xdmf its facets file and the HDF5 files, foam a case folder at ``path``; a ``.zip`` path of foam or xdmf: the
    zip). ``progress(fraction)`` is called while writers that count their work write (an
    exception it raises, e.g. ``mesher.Canceled``, stops the write and leaves no temporary
    file). ``options``: the output options (``ascii``, ``patch_types``), by default those the
    mesh was generated with."""
    path = Path(path)
    w = _WRITERS[format_for(path, format)]
    token = _PROGRESS.set(progress)
    try:
        if w.bundled and path.name.lower().endswith(".zip"):
            return [_write_zip(w, mesh, path, options)]
        return w.write(mesh, path, options)
    finally:
        _PROGRESS.reset(token)


def _write_zip(w: "Writer", mesh, target: Path, options) -> Path:
    """Everything the writer writes, as one zip: a foam case unzips into ``<stem>/``, xdmf into
    ``<stem>.xdmf``, ``<stem>.h5``, ``<stem>_facets.xdmf`` and ``<stem>_facets.h5`` (``<stem>`` =
    the zip's name without ``-<format>.zip``)."""
    import shutil
    import zipfile

    stem = target.name[:-len(".zip")].removesuffix(f"-{w.name}") or "mesh"
    work = Path(tempfile.mkdtemp(prefix=".bccmesh-", dir=target.parent))
    try:
        inner = work / stem if w.folder else work / f"{stem}{w.extensions[0]}"
        written = w.write(mesh, inner, options)
        with atomic_path(target) as tmp, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED,
                                                         compresslevel=1) as z:
            for f in written:
                z.write(f, f.relative_to(work).as_posix())
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return target


def write_download(mesh, folder: str | os.PathLike, format: str, options=None,
                   stem: str = "mesh") -> Path:
    """Writes the one downloadable file of the format into ``folder`` (named by
    ``Writer.download_name``: a zip for the formats of several files) and returns it."""
    w = _WRITERS[format_for("", format)]
    target = Path(folder) / w.download_name(stem)
    files = write_mesh(mesh, target, format, options=options)
    return files[0]


class WriteProgress:
    """A writer's count of its work (e.g. bytes to compress), reported to ``write_mesh``'s
    ``progress`` in steps of at least ``step`` of the total."""

    def __init__(self, total: float, step: float = 0.01):
        self.total, self.step = max(float(total), 1.0), step
        self.done = 0.0
        self._said = 0.0
        self._report = _PROGRESS.get()

    def add(self, amount: float) -> None:
        self.done += amount
        f = min(self.done / self.total, 1.0)
        if self._report is not None and f - self._said >= self.step:
            self._said = f
            self._report(f)


def _register_all() -> None:
    # Each module registers itself; the order of the imports is the order of the format list, and
    # an extension shared by several formats (.msh) means the first of them (Gmsh 4.1).
    from . import gmsh41, gmsh22, vtu, xdmf, abaqus, foam, fluent  # noqa: F401, I001


_register_all()
