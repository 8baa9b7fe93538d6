"""A ``.zip`` of TIFF slices (what many CT reconstructions export: ``slice_0001.tif`` ...), or of
one multi-page TIFF. Members are sorted naturally (``s2`` before ``s10``); directories, hidden
files and ``__MACOSX`` entries are ignored. Declared member sizes are capped (see ``_zip``), each
slice must have the first slice's shape and dtype."""
from __future__ import annotations

import io
import re

import numpy as np

from ...errors import InputError
from . import register_reader
from ._base import Header, ReadContext
from ._zip import member_bytes, open_zip
from .tiff import open_tiff, tiff_data, tiff_header


def natural_key(name: str):
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", name)]


def _slices(infos, ctx: ReadContext):
    members = []
    for i in infos:
        base = i.filename.rsplit("/", 1)[-1]
        if i.filename.startswith("__MACOSX/") or base.startswith("."):
            continue
        if base.lower().endswith((".tif", ".tiff")):
            members.append(i)
    if not members:
        raise InputError("the archive holds no .tif/.tiff slices", field="archive",
                         source=ctx.source)
    return sorted(members, key=lambda i: natural_key(i.filename))


def peek(path, ctx: ReadContext) -> Header:
    with open_zip(path, ctx) as (zf, infos):
        members = _slices(infos, ctx)
        with zf.open(members[0]) as fh:
            fh.MAX_SEEK_READ = 1 << 20  # seeking forward inflates in 1 MiB steps, not 16
            with open_tiff(fh, ctx) as tif:
                first = tiff_header(tif, ctx, None, every_page=False,
                                    slice_2d=len(members) > 1)
    if len(members) == 1:
        first.private["members"] = [members[0].filename]
        return first
    z, y, x = first.shape
    h = Header((z * len(members), y, x), first.dtype, spacing=first.spacing, info=first.info)
    h.info["slices"] = len(members)
    h.private["members"] = [m.filename for m in members]
    return h


def read(path, ctx: ReadContext, h: Header) -> np.ndarray:
    names = h.private["members"]
    out = np.empty(h.shape, dtype=h.dtype)  # within max_voxels: checked by the caller
    z = 0
    with open_zip(path, ctx) as (zf, _):
        for name in names:
            data = member_bytes(zf, zf.getinfo(name), ctx)
            with open_tiff(io.BytesIO(data), ctx) as tif:
                sh = tiff_header(tif, ctx, len(data), slice_2d=len(names) > 1)
                if sh.shape[1:] != h.shape[1:] or sh.dtype != h.dtype or z + sh.shape[0] > h.shape[0]:
                    raise InputError(f"slice {name!r} has shape {sh.shape[1:]} and dtype "
                                     f"{sh.dtype}, the first slice {h.shape[1:]} and {h.dtype}",
                                     field="archive", source=ctx.source)
                out[z:z + sh.shape[0]] = tiff_data(tif, ctx, sh)
                z += sh.shape[0]
    if z != h.shape[0]:
        raise InputError(f"the slices hold {z} z layers, expected {h.shape[0]}",
                         field="archive", source=ctx.source)
    return out


register_reader("tiff-zip", [".zip"], peek=peek, read=read)
