"""What every volume reader shares: the header record, the dtype rules and the size checks that
run between reading a header and reading data (header first, then data).

A reader never allocates the data array before :func:`check_header` has accepted the header; a
compressed stream is always read through :func:`read_capped`, which stops at the number of bytes
the header promised.
"""
from __future__ import annotations

import os
import zlib
from dataclasses import dataclass, field
from typing import BinaryIO, Optional

import numpy as np

from ...errors import InputError, LimitError

#: Dtypes a volume may have: booleans, integers, reals. Complex, object, structured, strings,
#: dates are refused (there is no inside rule for them).
ALLOWED_KINDS = "biuf"

#: Chunk of a streamed read (bytes).
CHUNK_BYTES = 1 << 22


@dataclass
class Header:
    """What a reader learns before reading data. ``shape`` is (Z, Y, X); ``spacing`` and
    ``origin`` are (x, y, z) in physical units, or None when the file does not say. ``origin``
    is the first voxel's corner in voxel space, whose axes are the array's: the first voxel's
    centre, origin + spacing / 2, is at the header's position in both spaces."""

    shape: tuple[int, int, int]
    dtype: np.dtype
    spacing: Optional[tuple[float, float, float]] = None
    origin: Optional[tuple[float, float, float]] = None
    info: dict = field(default_factory=dict)
    #: 3 by 3, columns: the world (scanner) vectors of the array's x, y, z axes per unit of
    #: length (unit vectors for a rotation or flip); None when the file has no orientation
    direction: Optional[np.ndarray] = None
    #: uncompressed voxel data stored in a file at an offset: the caller checks that the file
    #: holds header.nbytes from there (exactly, with ``exact_size``) before reading
    data_path: Optional[str] = None
    data_offset: Optional[int] = None
    exact_size: bool = False
    #: reader-private details (offsets, encodings, member names), never shown to the user
    private: dict = field(default_factory=dict)

    @property
    def n_voxels(self) -> int:
        return int(np.prod(self.shape, dtype=np.int64)) if self.shape else 0

    @property
    def nbytes(self) -> int:
        return self.n_voxels * self.dtype.itemsize


def check_dtype(dtype, source: str, field: str = "dtype") -> np.dtype:
    """Refuse dtypes without an inside rule; never touch object dtypes."""
    try:
        dt = np.dtype(dtype)
    except TypeError as e:  # e.g. an unknown name
        raise InputError(f"unknown data type {dtype!r}", field=field, source=source) from None
    if dt.fields is not None or dt.hasobject or dt.kind not in ALLOWED_KINDS or dt.subdtype:
        raise InputError(f"unsupported data type {dt.str} ({dt.name}): need bool, integer or "
                         "real voxels", field=field, source=source)
    return dt


def as_shape3(shape, source: str, field: str = "shape", *, slice_2d: bool = False
              ) -> tuple[int, int, int]:
    """A 3-D (Z, Y, X) shape; extra unit axes are dropped. A 2-D array is refused (it would be
    meshed as a slab one voxel thick), unless ``slice_2d``: one slice of a stack of slices."""
    shape = tuple(int(n) for n in shape)
    if any(n < 0 for n in shape):
        raise InputError(f"negative size in shape {shape}", field=field, source=source)
    core = list(shape)
    while len(core) > 3 and 1 in core:
        core.remove(1)
    if len(core) == 2 and slice_2d:
        core = [1] + core
    if len(core) != 3:
        raise InputError(f"need a 3-D volume, the file holds an array of shape {shape}",
                         field=field, source=source)
    if 0 in core:
        raise InputError(f"empty volume (shape {tuple(core)})", field=field, source=source)
    return tuple(core)  # type: ignore[return-value]


def check_header(h: Header, source: str, max_voxels: int) -> None:
    """The checks between header and data: dtype allowed, voxel count within ``max_voxels``."""
    check_dtype(h.dtype, source)
    n = h.n_voxels
    if n > max_voxels:
        raise LimitError(f"the header promises {n} voxels (shape {h.shape}), more than the "
                         f"limit max_voxels = {max_voxels}", limit="max_voxels", value=n,
                         field="shape", source=source)


def check_data_size(h: Header, source: str) -> None:
    """For uncompressed data in a file: the file must hold what the header promises."""
    if h.data_path is not None and h.data_offset is not None:
        check_file_holds(h.data_path, h.data_offset, h.nbytes, source, exact=h.exact_size,
                         what="shape x dtype" if h.exact_size else "header")


def check_file_holds(path, offset: int, nbytes: int, source: str, *, exact: bool = False,
                     what: str = "header") -> None:
    """Refuse a file that is shorter than its header promises (before allocating anything)."""
    size = os.path.getsize(path)
    have = size - offset
    if have < nbytes:
        raise InputError(f"the {what} promises {nbytes} bytes of voxel data but the file holds "
                         f"only {max(have, 0)} (truncated file?)", field="data", source=source)
    if exact and have != nbytes:
        raise InputError(f"the file holds {have} bytes but the {what} gives {nbytes}: wrong "
                         "shape or dtype?", field="shape", source=source)


def read_capped(stream: BinaryIO, nbytes: int, source: str, *, strict_end: bool = True,
                what: str = "header") -> bytearray:
    """Read exactly ``nbytes`` from a (possibly decompressing) stream into one preallocated
    buffer, in chunks; refuse a stream that ends early or, with ``strict_end``, one that holds
    more than promised (a decompression bomb never gets past ``nbytes`` + 1 byte)."""
    buf = bytearray(nbytes)
    view = memoryview(buf)
    pos = 0
    while pos < nbytes:
        n = stream.readinto(view[pos:pos + CHUNK_BYTES]) if hasattr(stream, "readinto") else None
        if n is None:
            chunk = stream.read(min(CHUNK_BYTES, nbytes - pos))
            n = len(chunk)
            view[pos:pos + n] = chunk
        if not n:
            raise InputError(f"the {what} promises {nbytes} bytes of voxel data but the data "
                             f"end after {pos} (truncated file?)", field="data", source=source)
        pos += n
    if strict_end and stream.read(1):
        raise InputError(f"the data hold more than the {nbytes} bytes the {what} promises",
                         field="data", source=source)
    return buf


class ZlibReader:
    """A file-like reader over a zlib stream (MetaImage ``CompressedData``) that never inflates
    more than asked: each :meth:`read` inflates at most ``n`` bytes (``max_length``), so memory
    stays at one compressed chunk plus ``n`` whatever the compression ratio. (gzip and bz2
    streams use :mod:`gzip` / :mod:`bz2` file objects, which are bounded the same way.)"""

    def __init__(self, raw: BinaryIO, wbits: int = 15):
        self.raw = raw
        self.d = zlib.decompressobj(wbits)

    def read(self, n: int = CHUNK_BYTES) -> bytes:
        out = bytearray()
        while len(out) < n and not self.d.eof:
            data = self.d.unconsumed_tail or self.raw.read(CHUNK_BYTES // 4)
            if not data:
                break
            try:
                out += self.d.decompress(data, n - len(out))
            except zlib.error as e:
                raise InputError(f"corrupt compressed data ({e})", field="data") from None
        return bytes(out)


def buffer_to_array(buf, h: Header, file_shape=None, fortran: bool = False) -> np.ndarray:
    """The header's (Z, Y, X) array over a byte buffer, in native byte order. ``file_shape`` is
    the shape stored in the file (it may have unit axes); ``fortran`` when its first axis is
    fastest. Copies only when the byte order or the memory order must change."""
    file_shape = tuple(file_shape) if file_shape is not None else h.shape
    a = np.frombuffer(buf, dtype=h.dtype, count=h.n_voxels)
    a = a.reshape(file_shape[::-1]).T if fortran else a.reshape(file_shape)
    a = np.ascontiguousarray(a).reshape(h.shape)
    return native(a)


def native(a: np.ndarray) -> np.ndarray:
    if a.dtype.byteorder not in ("=", "|"):
        a = a.astype(a.dtype.newbyteorder("="))
    return a


@dataclass
class ReadContext:
    """What a reader gets besides the path: the options (a ``MeshOptions``), the file name shown
    in errors, and the voxel limit (decompressed bytes are capped at ``max_bytes``)."""

    options: object
    source: str
    max_voxels: int

    @property
    def max_bytes(self) -> int:
        # the largest allowed dtype is 8 bytes; 1 MiB of headroom for headers inside members
        return self.max_voxels * 8 + (1 << 20)
