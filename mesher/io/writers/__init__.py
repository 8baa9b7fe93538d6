"""Mesh writers: one module per format behind one registry (like meshio's ``register_format``).

``write_mesh(mesh, path, format=None, progress=None)`` picks the writer from ``format`` or the
file extension. Every writer writes to a temporary name beside the target and renames it, so that
a reader never sees half a file. A writer whose file takes long may tell how far it is with
:class:`WriteProgress` (``progress(fraction)`` of ``write_mesh``); the others need not.
"""
from __future__ import annotations

import os
import tempfile
from contextlib import contextmanager
from contextvars import ContextVar
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from ...errors import InputError


@dataclass(frozen=True)
class Writer:
    name: str
    extensions: tuple[str, ...]
    write: Callable  # write(mesh, path: Path) -> list[Path] of the files written
    description: str


_WRITERS: dict[str, Writer] = {}


def register_writer(name: str, extensions: tuple[str, ...], write: Callable, description: str) -> None:
    _WRITERS[name] = Writer(name, extensions, write, description)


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
               progress: Callable[[float], object] | None = None) -> list[Path]:
    """Writes ``mesh`` to ``path``; returns the files written (vtu also writes the patches).
    ``progress(fraction)`` is called while writers that count their work write (an exception it
    raises, e.g. ``mesher.Canceled``, stops the write and leaves no temporary file)."""
    path = Path(path)
    token = _PROGRESS.set(progress)
    try:
        return _WRITERS[format_for(path, format)].write(mesh, path)
    finally:
        _PROGRESS.reset(token)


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


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextmanager
def atomic_path(path: Path):
    """Yields a temporary path in the target's folder; renames it to ``path`` on success."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


@contextmanager
def atomic_dir(parent: Path):
    """Yields a temporary folder in ``parent`` for writers whose files refer to each other by
    name (XDMF + HDF5): write the final names there; each is renamed into ``parent`` on success."""
    parent = Path(parent)
    tmp = Path(tempfile.mkdtemp(prefix=".bccmesh-", dir=parent))
    try:
        yield tmp
        for f in sorted(tmp.iterdir(), key=lambda f: f.suffix in (".xdmf", ".xmf")):
            os.chmod(f, 0o666 & ~_umask())
            os.replace(f, parent / f.name)  # the file that refers to the others goes last
    finally:
        for f in tmp.iterdir():
            f.unlink()
        tmp.rmdir()


def _register_all() -> None:
    from . import abaqus, gmsh22, gmsh41, vtu, xdmf  # noqa: F401  (each registers itself)


_register_all()
