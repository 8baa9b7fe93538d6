"""Multi-page TIFF stacks (``.tif``, ``.tiff``) via tifffile: one page per z slice, grey values
only (one sample per pixel).

Spacing: ImageJ files give x, y from the resolution tags and z from their ``spacing`` entry;
other files give x, y from the resolution tags when the unit is none or centimetre (z is then
taken equal to x), never from inch-based display resolutions (72 dpi is not a voxel size).

Safety: the IFDs are read first; every strip or tile must lie inside the file, the compression
must be one we can bound, and a deflate strip is inflated once with a cap (``max_length``) to
check that it does not hold more than its page promises, before tifffile decodes it.
"""
from __future__ import annotations

import logging
import os
import struct
import zlib
from contextlib import contextmanager

import numpy as np
import tifffile

from ...errors import InputError
from . import register_reader
from ._base import Header, ReadContext, as_shape3, check_dtype, check_header

#: bytes per value of the TIFF field types (BYTE, ASCII, SHORT, LONG, RATIONAL, ..., IFD8)
_TYPE_SIZES = {1: 1, 2: 1, 3: 2, 4: 4, 5: 8, 6: 1, 7: 1, 8: 2, 9: 4, 10: 8, 11: 4, 12: 8, 13: 4,
               16: 8, 17: 8, 18: 8}
#: TIFF compressions accepted: none, LZW, deflate (three tag values), packbits.
_DEFLATE = {8, 32946, 50013}
_ALLOWED_COMPRESSION = {1, 5, 32773} | _DEFLATE


class _Warnings(logging.Handler):
    """tifffile reports a broken IFD chain as a log warning and returns fewer pages; we refuse."""

    SIGNS = ("invalid page offset", "corrupted", "truncated", "invalid tag")

    def __init__(self):
        super().__init__(logging.WARNING)
        self.bad: list[str] = []

    def emit(self, record):
        msg = record.getMessage()
        # tifffile logs what it could not parse as an error and goes on without it
        if record.levelno >= logging.ERROR or any(s in msg for s in self.SIGNS):
            self.bad.append(msg.split(">")[-1].strip().rstrip("')\""))  # the text, no repr


@contextmanager
def tiff_checked(ctx: ReadContext):
    """Run tifffile parsing; refuse the file if tifffile found its structure broken."""
    log = logging.getLogger("tifffile")
    h = _Warnings()
    log.addHandler(h)
    propagate, log.propagate = log.propagate, False
    try:
        yield
    finally:
        log.removeHandler(h)
        log.propagate = propagate
    if h.bad:
        raise InputError(f"broken TIFF structure ({h.bad[0][:120]}; truncated file?)",
                         field="data", source=ctx.source)


def open_tiff(fh_or_path, ctx: ReadContext) -> tifffile.TiffFile:
    tif = None
    try:
        with tiff_checked(ctx):  # what tifffile logs while opening is the file's fault too
            tif = tifffile.TiffFile(fh_or_path)
        return tif
    except InputError:
        if tif is not None:
            tif.close()
        raise
    except (tifffile.TiffFileError, ValueError, OSError, EOFError, IndexError, KeyError) as e:
        raise InputError(f"not a readable TIFF ({str(e).splitlines()[0][:120]})",
                         field="header", source=ctx.source) from None


def _spacing(tif: tifffile.TiffFile, info: dict):
    page = tif.pages[0]
    tags = page.tags
    xr, yr, unit = tags.get("XResolution"), tags.get("YResolution"), tags.get("ResolutionUnit")
    unit = int(unit.value) if unit is not None else 2
    ij = tif.imagej_metadata if tif.is_imagej else None

    def inv(tag):
        num, den = tag.value
        return float(den) / float(num) if num else None

    sx = inv(xr) if xr is not None else None
    sy = inv(yr) if yr is not None else None
    if ij is not None:
        sx, sy = sx or 1.0, sy or 1.0
        sz = float(ij.get("spacing", sx))
        if ij.get("unit"):
            info["unit"] = str(ij["unit"])
        return (sx, sy, sz)
    if sx is None or sy is None:
        return None
    if unit == 2:  # inch: a display resolution
        if (sx, sy) != (1.0, 1.0):
            info["tiff_resolution_ignored"] = f"{1 / sx:g} x {1 / sy:g} dpi"
        return None
    if unit == 1 and (sx, sy) == (1.0, 1.0):
        return None
    if unit == 3:
        info["unit"] = "cm"
    info["spacing_z_assumed"] = "equal to x (the TIFF gives no slice distance)"
    return (sx, sy, sx)


def check_ifd_chain(fh, file_size: int, ctx: ReadContext) -> int:
    """Walks the chain of IFDs (the pages' directories) of the TIFF in ``fh``: each one, with
    its pointer to the next, must lie inside the file, and the chain must end with pointer 0.
    tifffile instead stops at a broken link and returns the pages before it (a truncated stack
    would be read as a thinner volume). Returns the number of IFDs."""
    def broken(what: str) -> InputError:
        return InputError(f"{what} (truncated file?)", field="data", source=ctx.source)

    fh.seek(0)
    head = fh.read(16)
    order = {b"II": "<", b"MM": ">"}.get(head[:2])
    if order is None or len(head) < 8:
        raise broken("no TIFF header")
    version = struct.unpack(order + "H", head[2:4])[0]
    if version == 43:  # BigTIFF: 8-byte offsets and counts, 20-byte entries
        if len(head) < 16:
            raise broken("no BigTIFF header")
        ofmt, cfmt, entry, offset = "Q", "Q", 20, struct.unpack(order + "Q", head[8:16])[0]
    else:
        ofmt, cfmt, entry, offset = "I", "H", 12, struct.unpack(order + "I", head[4:8])[0]
    osize, csize = struct.calcsize(ofmt), struct.calcsize(cfmt)
    seen: set[int] = set()
    while offset:
        if offset in seen:
            raise InputError("the TIFF's page directories form a loop", field="data",
                             source=ctx.source)
        seen.add(offset)
        if offset + csize > file_size:
            raise broken(f"page {len(seen)}'s directory starts at byte {offset} but the file "
                         f"holds {file_size}")
        fh.seek(offset)
        count = struct.unpack(order + cfmt, fh.read(csize))[0]
        end = offset + csize + count * entry + osize
        if end > file_size:
            raise broken(f"page {len(seen)}'s directory ends at byte {end} but the file holds "
                         f"{file_size}")
        entries = fh.read(count * entry + osize)
        for i in range(count):  # tag values too long for their entry are stored elsewhere
            e = entries[i * entry:(i + 1) * entry]
            tag, typ = struct.unpack(order + "HH", e[:4])
            n = struct.unpack(order + ofmt, e[4:4 + osize])[0]
            size = n * _TYPE_SIZES.get(typ, 1)
            if size > osize:
                at = struct.unpack(order + ofmt, e[4 + osize:4 + 2 * osize])[0]
                if at + size > file_size:
                    raise broken(f"page {len(seen)}'s tag {tag} lies up to byte {at + size} but "
                                 f"the file holds {file_size}")
        offset = struct.unpack(order + ofmt, entries[-osize:])[0]
    return len(seen)


def tiff_header(tif: tifffile.TiffFile, ctx: ReadContext, file_size: int | None, *,
                every_page: bool = True, slice_2d: bool = False) -> Header:
    """Shape, dtype and spacing from the IFDs; refuses colour images and data outside the
    file. ``file_size`` None skips the bounds checks (streams whose size is checked elsewhere);
    ``every_page`` False checks only the first page (for streams where seeking back is slow;
    the caller checks every page before decoding); ``slice_2d``: a single 2-D image is one
    slice of a stack (else it is refused: not a volume)."""
    if file_size is not None:
        check_ifd_chain(tif.filehandle, file_size, ctx)
    with tiff_checked(ctx):
        return _tiff_header(tif, ctx, file_size, every_page, slice_2d)


def _shaped_size(tif: tifffile.TiffFile) -> int | None:
    """The voxel count a tifffile-written ("shaped") TIFF's description promises."""
    try:
        meta = tif.shaped_metadata if tif.is_shaped else None
        return int(np.prod(meta[0]["shape"], dtype=np.int64)) if meta else None
    except (KeyError, TypeError, ValueError, IndexError):
        return None


def _tiff_header(tif: tifffile.TiffFile, ctx: ReadContext, file_size: int | None,
                 every_page: bool, slice_2d: bool) -> Header:
    if not tif.series:
        raise InputError("the TIFF holds no image", field="header", source=ctx.source)
    s = tif.series[0]
    promised = _shaped_size(tif)
    if promised is not None and promised != int(np.prod(s.shape, dtype=np.int64)):
        raise InputError(f"the TIFF's description promises {promised} values, its pages hold "
                         f"{int(np.prod(s.shape, dtype=np.int64))} (truncated file?)",
                         field="data", source=ctx.source)
    if tif.is_imagej:
        images = int((tif.imagej_metadata or {}).get("images", 1))
        found = int(np.prod([n for a, n in zip(s.axes, s.shape) if a not in "YXS"], dtype=np.int64))
        if images != found:
            raise InputError(f"the ImageJ header promises {images} images, the file holds "
                             f"{found} (truncated file?)", field="data", source=ctx.source)
    axes = "".join(a for a, n in zip(s.axes, s.shape) if n != 1)
    if "S" in axes or "C" in axes:
        raise InputError(f"colour or multi-channel TIFF (axes {s.axes}, shape {s.shape}): need "
                         "one grey value per voxel", field="header", source=ctx.source)
    dtype = check_dtype(s.dtype, ctx.source)
    shape = as_shape3(s.shape, ctx.source, slice_2d=slice_2d)
    h = Header(shape, dtype)
    check_header(h, ctx.source, ctx.max_voxels)  # before walking the pages
    for i, page in enumerate(tif.pages):
        if i >= (shape[0] if every_page else 1):
            break
        c = int(page.compression)
        if c not in _ALLOWED_COMPRESSION:
            raise InputError(f"unsupported TIFF compression {page.compression!r}",
                             field="compression", source=ctx.source)
        if file_size is not None:
            for off, cnt in zip(page.dataoffsets, page.databytecounts):
                if off + cnt > file_size:
                    raise InputError(f"page {page.index} promises data up to byte {off + cnt} "
                                     f"but the file holds {file_size} (truncated file?)",
                                     field="data", source=ctx.source)
    offset = getattr(s, "dataoffset", None)
    if file_size is not None and offset is not None and offset + s.nbytes > file_size:
        raise InputError(f"the TIFF promises {s.nbytes} bytes of voxel data from byte {offset} "
                         f"but the file holds {file_size} (truncated file?)", field="data",
                         source=ctx.source)
    info: dict = {}
    spacing = _spacing(tif, info)
    return Header(shape, dtype, spacing=spacing, info=info)


def check_strips(tif: tifffile.TiffFile, ctx: ReadContext, n_pages: int) -> None:
    """Inflate each deflate strip once with a cap: none may hold more than its segment."""
    fh = tif.filehandle
    for i, page in enumerate(tif.pages):
        if i >= n_pages:
            break
        if int(page.compression) not in _DEFLATE:
            continue
        bps = int(np.dtype(page.dtype).itemsize)
        if page.is_tiled:
            seg = page.tilewidth * page.tilelength * max(page.tiledepth, 1) * bps
        else:
            seg = page.imagewidth * min(page.rowsperstrip, page.imagelength) * bps
        seg *= page.samplesperpixel
        for off, cnt in zip(page.dataoffsets, page.databytecounts):
            fh.seek(off)
            d = zlib.decompressobj()
            try:
                out = d.decompress(fh.read(cnt), seg + 1)
            except zlib.error as e:
                raise InputError(f"page {page.index}: corrupt deflate data ({e})",
                                 field="data", source=ctx.source) from None
            if len(out) > seg or d.unconsumed_tail:
                raise InputError(f"page {page.index}: a compressed strip inflates to more than "
                                 f"the {seg} bytes its page promises", field="data",
                                 source=ctx.source)


def tiff_data(tif: tifffile.TiffFile, ctx: ReadContext, h: Header) -> np.ndarray:
    check_strips(tif, ctx, h.shape[0])
    try:
        with tiff_checked(ctx):
            a = tif.asarray(maxworkers=1)
    except InputError:
        raise
    except Exception as e:  # tifffile raises many kinds on corrupt data
        raise InputError(f"cannot decode the TIFF data ({str(e).splitlines()[0][:120]})",
                         field="data", source=ctx.source) from None
    return np.ascontiguousarray(a).reshape(h.shape)


def peek(path, ctx: ReadContext) -> Header:
    with open_tiff(path, ctx) as tif:
        return tiff_header(tif, ctx, os.path.getsize(path))


def read(path, ctx: ReadContext, h: Header) -> np.ndarray:
    with open_tiff(path, ctx) as tif:
        return tiff_data(tif, ctx, h)


register_reader("tiff", [".tif", ".tiff"], peek=peek, read=read)
