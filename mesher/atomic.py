"""The one way a file is written atomically, for the library, the service and the workers: to a
temporary sibling of the target, renamed over it once complete, so that a reader (a download, a
worker reading an upload, a solver reading a mesh) sees the old file or the whole new one, never
half of one. The temporary names start with a dot, which job file names never do.

* :func:`atomic_path` for writers that open the file by name (meshio, matplotlib, zipfile);
* :class:`AtomicWriter` for data that arrives in chunks (an upload, a download), with ``fsync``
  before the rename, since the bytes exist nowhere else;
* :func:`atomic_dir` for formats of several files that refer to each other by name (XDMF + HDF5);
* :func:`atomic_folder` for a folder replaced as a whole (an OpenFOAM ``polyMesh``), so that a
  reader never sees two meshes mixed.
"""
from __future__ import annotations

import os
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path


def umask() -> int:
    """The process's umask (read by setting it, so set back at once)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _temp_sibling(path: Path) -> Path:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    return Path(tmp)


def _publish(tmp: Path, path: Path) -> None:
    # mkstemp creates 0600; the file gets the mode a plain open() would have given it
    os.chmod(tmp, 0o666 & ~umask())
    os.replace(tmp, path)


@contextmanager
def atomic_path(path: Path):
    """Yields a temporary path in the target's folder; renames it to ``path`` on success,
    removes it on any exception."""
    path = Path(path)
    tmp = _temp_sibling(path)
    try:
        yield tmp
        _publish(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


class AtomicWriter:
    """File-like writer to ``path`` through a temporary sibling; :meth:`commit` syncs it and
    renames it into place, :meth:`abort` (or leaving the ``with`` block by an exception) removes
    it. The target's folder must exist (a job folder that was deleted is never recreated)."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.tmp = _temp_sibling(self.path)
        self._f = open(self.tmp, "wb")
        self.size = 0

    def write(self, data: bytes) -> int:
        self._f.write(data)
        self.size += len(data)
        return len(data)

    def commit(self) -> Path:
        self._f.flush()
        os.fsync(self._f.fileno())
        self._f.close()
        _publish(self.tmp, self.path)
        return self.path

    def abort(self) -> None:
        if not self._f.closed:
            self._f.close()
        self.tmp.unlink(missing_ok=True)

    def __enter__(self) -> "AtomicWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None:
            self.abort()
        elif not self._f.closed:
            self.commit()


@contextmanager
def atomic_dir(parent: Path):
    """Yields a temporary folder in ``parent`` for writers whose files refer to each other by
    name (XDMF + HDF5): write the final names there; each is renamed into ``parent`` on success."""
    parent = Path(parent)
    tmp = Path(tempfile.mkdtemp(prefix=".bccmesh-", dir=parent))
    try:
        yield tmp
        for f in sorted(tmp.iterdir(), key=lambda f: f.suffix in (".xdmf", ".xmf")):
            _publish(f, parent / f.name)  # the file that refers to the others goes last
    finally:
        for f in tmp.iterdir():
            f.unlink()
        tmp.rmdir()


@contextmanager
def atomic_folder(target: Path):
    """Yields a temporary folder beside ``target`` to fill; on success it takes ``target``'s
    place as a whole (a previous ``target`` is moved aside first, then removed)."""
    target = Path(target)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent))
    try:
        yield tmp
        mode = 0o777 & ~umask()
        os.chmod(tmp, mode)
        for f in tmp.rglob("*"):
            if f.is_file():
                os.chmod(f, mode & 0o666)
        old = None
        if target.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{target.name}.old.", dir=target.parent))
            os.replace(target, old / target.name)
        os.replace(tmp, target)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
