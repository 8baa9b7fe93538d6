"""NumPy ``.npz``: a zip of ``.npy`` members. One array, or the one named by the ``array``
option. The member's npy header is parsed from the stream (never unpickled; object dtypes are
refused) and its declared size must match the header before the data are inflated, with a cap."""
from __future__ import annotations

import numpy as np

from ...errors import InputError
from . import register_reader
from ._base import Header, ReadContext, as_shape3, buffer_to_array, read_capped
from ._zip import open_zip
from .npy import parse_npy_header


def _member(infos, ctx: ReadContext):
    name = ctx.options.array
    arrays = [i for i in infos if i.filename.endswith(".npy")]
    if name is not None:
        for i in arrays:
            if i.filename in (name, name + ".npy"):
                return i
        raise InputError(f"no array {name!r} in the archive (it holds: "
                         f"{', '.join(i.filename[:-4] for i in arrays[:20]) or 'nothing'})",
                         field="array", source=ctx.source)
    if len(arrays) != 1:
        raise InputError(f"the archive holds {len(arrays)} arrays "
                         f"({', '.join(i.filename[:-4] for i in arrays[:20])}): choose one "
                         "with the array option", field="array", source=ctx.source)
    return arrays[0]


def peek(path, ctx: ReadContext) -> Header:
    with open_zip(path, ctx) as (zf, infos):
        info = _member(infos, ctx)
        with zf.open(info) as fh:
            shape, dtype, fortran = parse_npy_header(fh, ctx.source)
            offset = fh.tell()
    h = Header(as_shape3(shape, ctx.source), dtype,
               info={"array": info.filename[:-4]},
               private={"member": info.filename, "offset": offset, "fortran": fortran,
                        "file_shape": tuple(shape), "declared": info.file_size})
    return h


def read(path, ctx: ReadContext, h: Header) -> np.ndarray:
    p = h.private
    if p["declared"] != p["offset"] + h.nbytes:
        raise InputError(f"member {p['member']!r} declares {p['declared']} bytes, its npy "
                         f"header needs {p['offset'] + h.nbytes}", field="data",
                         source=ctx.source)
    with open_zip(path, ctx) as (zf, _):
        with zf.open(p["member"]) as fh:
            fh.read(p["offset"])
            buf = read_capped(fh, h.nbytes, ctx.source)
    return buffer_to_array(buf, h, p["file_shape"], p["fortran"])


register_reader("npz", [".npz"], peek=peek, read=read)
