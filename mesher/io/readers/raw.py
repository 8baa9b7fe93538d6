"""Headerless raw voxels (``.raw``, ``.bin``, ``.dat``): the user gives ``shape`` (Z, Y, X),
``dtype`` and ``byte_order``; the file size must equal shape x itemsize exactly."""
from __future__ import annotations

import numpy as np

from ...errors import InputError
from . import register_reader
from ._base import Header, ReadContext, as_shape3, check_dtype


def peek(path, ctx: ReadContext) -> Header:
    o = ctx.options
    if o.shape is None:
        raise InputError("a headerless raw file needs shape Z Y X", field="shape",
                         source=ctx.source)
    if o.dtype is None:
        raise InputError("a headerless raw file needs dtype (e.g. uint8)", field="dtype",
                         source=ctx.source)
    dt = check_dtype(o.dtype, ctx.source)
    dt = dt.newbyteorder("<" if o.byte_order == "little" else ">")
    return Header(as_shape3(o.shape, ctx.source), dt, data_path=str(path), data_offset=0,
                  exact_size=True)


def read(path, ctx: ReadContext, h: Header) -> np.ndarray:
    a = np.fromfile(path, dtype=h.dtype, count=h.n_voxels)
    return a.reshape(h.shape).astype(h.dtype.newbyteorder("="), copy=False)


register_reader("raw", [".raw", ".bin", ".dat"], peek=peek, read=read)
