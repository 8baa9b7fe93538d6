"""NRRD (``.nrrd`` attached, ``.nhdr`` detached) via pynrrd's header parser; the data are read
here, not by pynrrd, so that gzip/bz2 streams are inflated with a cap (pynrrd inflates a whole
stream whatever its header says).

NRRD axes are listed fastest first (x, y, z): ``sizes`` [X, Y, Z] is our shape (Z, Y, X).
Spacing: the lengths of ``space directions`` (else ``spacings``), the direction those vectors
divided by them (world = space origin + sum of index_a * direction vector of axis a, in the
header's ``space``); origin: ``space origin`` is the first voxel's centre, our origin its corner
(origin - s/2)."""
from __future__ import annotations

import bz2
import gzip
import io
import os

import numpy as np
import nrrd as pynrrd

from ...errors import InputError
from . import register_reader
from ._base import Header, ReadContext, as_shape3, buffer_to_array, check_dtype, read_capped
from ._detached import sibling

_TYPES = {
    "i1": ("signed char", "int8", "int8_t"),
    "u1": ("uchar", "unsigned char", "uint8", "uint8_t"),
    "i2": ("short", "short int", "signed short", "signed short int", "int16", "int16_t"),
    "u2": ("ushort", "unsigned short", "unsigned short int", "uint16", "uint16_t"),
    "i4": ("int", "signed int", "int32", "int32_t"),
    "u4": ("uint", "unsigned int", "uint32", "uint32_t"),
    "i8": ("longlong", "long long", "long long int", "signed long long", "signed long long int",
           "int64", "int64_t"),
    "u8": ("ulonglong", "unsigned long long", "unsigned long long int", "uint64", "uint64_t"),
    "f4": ("float",),
    "f8": ("double",),
}
_DTYPE = {name: code for code, names in _TYPES.items() for name in names}
#: The longest header we parse (a header is text of a few hundred bytes).
MAX_HEADER_BYTES = 1 << 16


def _dtype(header, source):
    t = str(header.get("type", "")).strip().lower()
    if t not in _DTYPE:
        raise InputError(f"unsupported NRRD type {t!r}", field="type", source=source)
    code = _DTYPE[t]
    if int(code[1]) > 1:
        endian = str(header.get("endian", "little")).strip().lower()
        code = ("<" if endian == "little" else ">") + code
    return check_dtype(code, source, field="type")


def _geometry(header, n):
    directions = header.get("space directions")
    spacing = origin = direction = None
    info = {}
    if directions is not None:
        d = np.array([row for row in directions if row is not None and not np.all(np.isnan(row))],
                     dtype=float)
        if d.shape[0] >= 3:
            d = d[-3:, :3] if d.shape[1] >= 3 else None
    else:
        d = None
    if d is not None and d.shape == (3, 3) and np.all(np.isfinite(d)):
        lengths = np.linalg.norm(d, axis=1)
        if np.all(lengths > 0):
            spacing = tuple(float(v) for v in lengths)
            direction = (d / lengths[:, None]).T  # row a of d is axis a's vector: a column
            info["space_directions"] = d.tolist()
            if header.get("space") is not None:
                info["space"] = str(header["space"])
    elif header.get("spacings") is not None:
        sp = [float(v) for v in np.asarray(header["spacings"], dtype=float) if not np.isnan(v)]
        if len(sp) >= 3:
            spacing = tuple(sp[-3:])
    if header.get("space origin") is not None and spacing is not None:
        o = np.asarray(header["space origin"], dtype=float)[:3]
        origin = tuple(float(v) for v in o - 0.5 * np.array(spacing))
    return spacing, origin, direction, info


def peek(path, ctx: ReadContext) -> Header:
    src = ctx.source
    with open(path, "rb") as fh:
        head = fh.read(MAX_HEADER_BYTES + 1)
    if not head.startswith(b"NRRD"):
        raise InputError("not a NRRD file (no NRRD magic)", field="header", source=src)
    end = head.find(b"\n\n")
    if end < 0 and len(head) > MAX_HEADER_BYTES:
        raise InputError(f"NRRD header longer than {MAX_HEADER_BYTES} bytes", field="header",
                         source=src)
    text = head[:end + 2] if end >= 0 else head
    data_start = len(text)
    try:
        header = pynrrd.read_header(io.BytesIO(text))
    except (pynrrd.NRRDError, ValueError, UnicodeDecodeError, KeyError, TypeError) as e:
        raise InputError(f"bad NRRD header ({str(e).splitlines()[0][:120]})",
                         field="header", source=src) from None
    sizes = [int(v) for v in header["sizes"]]
    shape = as_shape3(sizes[::-1], src, field="sizes")
    dtype = _dtype(header, src)
    spacing, origin, direction, info = _geometry(header, len(sizes))
    encoding = str(header.get("encoding", "raw")).strip().lower()
    if encoding not in ("raw", "gzip", "gz", "bzip2", "bz2", "ascii", "text", "txt"):
        raise InputError(f"unsupported NRRD encoding {encoding!r}", field="encoding", source=src)
    data_file = header.get("data file", header.get("datafile"))
    if data_file is not None:
        data_path, start = str(sibling(path, data_file, src, "data file")), 0
    else:
        data_path, start = str(path), data_start
    line_skip = int(header.get("line skip", header.get("lineskip", 0)))
    byte_skip = int(header.get("byte skip", header.get("byteskip", 0)))
    if line_skip < 0 or byte_skip < -1:
        raise InputError("negative line skip or byte skip", field="header", source=src)
    if byte_skip == -1 and encoding not in ("raw",):
        raise InputError("byte skip -1 needs raw encoding", field="byte skip", source=src)
    h = Header(shape, dtype, spacing=spacing, origin=origin, info=info, direction=direction,
               private={"encoding": encoding, "data_path": data_path, "start": start,
                        "line_skip": line_skip, "byte_skip": byte_skip})
    if encoding == "raw" and line_skip == 0:
        h.data_path = data_path
        h.data_offset = (os.path.getsize(data_path) - h.nbytes if byte_skip == -1
                         else start + byte_skip)
    return h


def read(path, ctx: ReadContext, h: Header) -> np.ndarray:
    p = h.private
    with open(p["data_path"], "rb") as fh:
        fh.seek(p["start"])
        for _ in range(p["line_skip"]):
            fh.readline(MAX_HEADER_BYTES)
        enc = p["encoding"]
        if enc == "raw":
            off = fh.tell() + p["byte_skip"] if p["byte_skip"] >= 0 else h.data_offset
            fh.seek(off)
            buf = read_capped(fh, h.nbytes, ctx.source, strict_end=False)
        elif enc in ("ascii", "text", "txt"):
            a = np.fromfile(fh, dtype=h.dtype.newbyteorder("="), count=h.n_voxels, sep=" ")
            if a.size != h.n_voxels:
                raise InputError(f"the header promises {h.n_voxels} values, the text holds "
                                 f"{a.size}", field="data", source=ctx.source)
            return a.reshape(h.shape)
        else:
            stream = gzip.GzipFile(fileobj=fh) if enc in ("gzip", "gz") else bz2.BZ2File(fh)
            try:
                skip = p["byte_skip"]
                if skip > 0:
                    read_capped(stream, skip, ctx.source, strict_end=False)
                buf = read_capped(stream, h.nbytes, ctx.source)
            except (OSError, EOFError) as e:
                raise InputError(f"corrupt compressed data ({e})", field="data",
                                 source=ctx.source) from None
    return buffer_to_array(buf, h)


register_reader("nrrd", [".nrrd", ".nhdr"], peek=peek, read=read)
