"""NumPy ``.npy``: the header (magic, version, dtype, shape, order) is parsed with
``numpy.lib.format`` before any data is read; object dtypes are refused there, and the data are
loaded with ``allow_pickle=False`` so nothing is ever unpickled."""
from __future__ import annotations

import numpy as np

from ...errors import InputError
from . import register_reader
from ._base import Header, ReadContext, as_shape3, check_dtype

_fmt = np.lib.format


def parse_npy_header(fh, source: str) -> tuple[tuple, np.dtype, bool]:
    """(shape, dtype, fortran_order) from an open .npy stream positioned at its start."""
    try:
        version = _fmt.read_magic(fh)
        if version == (1, 0):
            shape, fortran, dtype = _fmt.read_array_header_1_0(fh, max_header_size=10000)
        elif version in ((2, 0), (3, 0)):
            shape, fortran, dtype = _fmt.read_array_header_2_0(fh, max_header_size=10000)
        else:
            raise ValueError(f"unknown .npy version {version}")
    except (ValueError, EOFError, SyntaxError, TypeError) as e:
        raise InputError(f"not a valid .npy header ({str(e).splitlines()[0][:120]})",
                         field="header", source=source) from None
    return shape, check_dtype(dtype, source), fortran


def peek(path, ctx: ReadContext) -> Header:
    with open(path, "rb") as fh:
        shape, dtype, fortran = parse_npy_header(fh, ctx.source)
        offset = fh.tell()
    return Header(as_shape3(shape, ctx.source), dtype, data_path=str(path), data_offset=offset)


def read(path, ctx: ReadContext, h: Header) -> np.ndarray:
    a = np.load(path, allow_pickle=False)
    return np.ascontiguousarray(a.reshape(h.shape))


register_reader("npy", [".npy"], peek=peek, read=read)
