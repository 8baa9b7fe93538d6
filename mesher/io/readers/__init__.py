"""Volume readers: one module per file format behind one registry (meshio's pattern).

A format registers a ``peek`` (header only: shape, dtype, spacing, origin; no voxel data read)
and a ``read`` (the data, given the accepted header) under its file extensions::

    register_reader("nrrd", [".nrrd", ".nhdr"], peek=peek, read=read)

``peek(path, ctx) -> Header`` and ``read(path, ctx, header) -> np.ndarray`` of shape
``header.shape`` ([z, y, x]); ``ctx`` is a :class:`ReadContext` (options, file name, limits). The caller (:mod:`mesher.io`) runs the header
checks between the two, so a reader may allocate ``header.nbytes`` in ``read`` and nothing large
in ``peek``.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from ...errors import InputError
from ._base import Header, ReadContext

__all__ = ["Header", "ReadContext", "Reader", "register_reader", "reader_for", "readers", "extensions"]


@dataclass(frozen=True)
class Reader:
    name: str
    extensions: tuple[str, ...]
    peek: Callable
    read: Callable


_READERS: dict[str, Reader] = {}
_BY_EXTENSION: dict[str, Reader] = {}


def register_reader(name: str, extensions, *, peek: Callable, read: Callable) -> None:
    """Register a format under its extensions (lower case, with the dot; ``.nii.gz`` is one
    extension). A later registration of the same extension wins."""
    r = Reader(name, tuple(e.lower() for e in extensions), peek, read)
    _READERS[name] = r
    for e in r.extensions:
        _BY_EXTENSION[e] = r


def readers() -> dict[str, Reader]:
    return dict(_READERS)


def extensions() -> list[str]:
    return sorted(_BY_EXTENSION)


def reader_for(path, source: str | None = None) -> Reader:
    """The reader of a file, by its longest matching extension."""
    name = Path(path).name.lower()
    for ext in sorted(_BY_EXTENSION, key=len, reverse=True):
        if name.endswith(ext):
            return _BY_EXTENSION[ext]
    raise InputError(f"unknown volume format (known: {', '.join(extensions())}, or .json for "
                     "a CSG spec)", field="format", source=source or Path(path).name)


# The formats register themselves on import (one module each).
from . import metaimage, nifti, npy, npz, nrrd, raw, tiff, tiffzip  # noqa: E402,F401
