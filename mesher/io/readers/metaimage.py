"""MetaImage (ITK): ``.mha`` (header and data in one file) and ``.mhd`` (header naming a raw
file beside it). The header is ``Key = Value`` text; ours is a small parser of the keys a voxel
volume needs, and :func:`write_metaimage` the matching writer.

``DimSize`` is (X, Y, Z), our shape (Z, Y, X); ``ElementSpacing`` (x, y, z); ``Offset`` (or
``Origin``/``Position``) is the first voxel's centre, our origin its corner (offset - s/2).
``TransformMatrix`` (or ``Rotation``/``Orientation``) lists the world direction of each array
axis in turn, x's first (ITK's MetaImageIO reads it so: world = offset + sum of index_a *
spacing_a * direction_a).
``CompressedData = True`` is a zlib stream, inflated with a cap."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ...errors import InputError
from . import register_reader
from ._base import Header, ReadContext, ZlibReader, as_shape3, buffer_to_array, check_dtype, read_capped
from ._detached import sibling

_TYPES = {"MET_CHAR": "i1", "MET_UCHAR": "u1", "MET_SHORT": "i2", "MET_USHORT": "u2",
          "MET_INT": "i4", "MET_UINT": "u4", "MET_LONG": "i4", "MET_ULONG": "u4",
          "MET_LONG_LONG": "i8", "MET_ULONG_LONG": "u8", "MET_FLOAT": "f4", "MET_DOUBLE": "f8"}
_NAMES = {np.dtype(v).str[1:]: k for k, v in reversed(list(_TYPES.items()))}
MAX_HEADER_BYTES = 1 << 16


def parse_header(path, source: str) -> tuple[dict, int]:
    """(fields, offset of the first data byte). The header ends with the ElementDataFile line."""
    with open(path, "rb") as fh:
        head = fh.read(MAX_HEADER_BYTES)
    fields: dict = {}
    pos = 0
    while True:
        nl = head.find(b"\n", pos)
        if nl < 0:
            if len(head) >= MAX_HEADER_BYTES:
                raise InputError(f"MetaImage header longer than {MAX_HEADER_BYTES} bytes or "
                                 "without ElementDataFile", field="header", source=source)
            nl = len(head)
        line = head[pos:nl].decode("latin-1").strip()
        pos = nl + 1
        if line:
            key, eq, value = line.partition("=")
            if not eq:
                raise InputError(f"not a MetaImage header line: {line[:60]!r}", field="header",
                                 source=source)
            fields[key.strip()] = value.strip()
            if key.strip() == "ElementDataFile":
                return fields, pos
        if pos >= len(head):
            raise InputError("MetaImage header without ElementDataFile", field="header",
                             source=source)


def _floats(fields, keys, n, source):
    for k in keys:
        if k in fields:
            try:
                v = [float(t) for t in fields[k].split()]
            except ValueError:
                raise InputError(f"not numbers: {fields[k][:60]!r}", field=k, source=source) from None
            if len(v) < n:
                raise InputError(f"needs {n} numbers", field=k, source=source)
            return v[:n]
    return None


def peek(path, ctx: ReadContext) -> Header:
    src = ctx.source
    f, offset = parse_header(path, src)
    try:
        ndims = int(f.get("NDims", "3"))
        dims = [int(t) for t in f["DimSize"].split()]
    except (KeyError, ValueError):
        raise InputError("missing or bad DimSize/NDims", field="DimSize", source=src) from None
    if len(dims) != ndims:
        raise InputError(f"DimSize has {len(dims)} entries, NDims is {ndims}", field="DimSize",
                         source=src)
    if int(f.get("ElementNumberOfChannels", "1")) != 1:
        raise InputError("multi-channel image: need one value per voxel",
                         field="ElementNumberOfChannels", source=src)
    et = f.get("ElementType", "")
    if et not in _TYPES:
        raise InputError(f"unsupported element type {et!r}", field="ElementType", source=src)
    msb = (f.get("BinaryDataByteOrderMSB", f.get("ElementByteOrderMSB", "False")).lower()
           == "true")
    dtype = check_dtype(np.dtype(_TYPES[et]).newbyteorder(">" if msb else "<"), src,
                        field="ElementType")
    shape = as_shape3(dims[::-1], src, field="DimSize")
    spacing = _floats(f, ("ElementSpacing", "ElementSize"), min(ndims, 3), src)
    if spacing is not None:
        spacing = tuple(spacing + [1.0] * (3 - len(spacing)))
        if min(spacing) <= 0:
            raise InputError("spacing must be positive", field="ElementSpacing", source=src)
    offs = _floats(f, ("Offset", "Origin", "Position"), min(ndims, 3), src)
    origin = None
    if offs is not None:
        s = np.array(spacing or (1.0, 1.0, 1.0))
        offs = offs + [0.0] * (3 - len(offs))
        origin = tuple(float(v) for v in np.array(offs) - 0.5 * s)
    info = {}
    direction = None
    tm = _floats(f, ("TransformMatrix", "Rotation", "Orientation"), 9, src) if ndims >= 3 else None
    if tm is not None:
        if not all(np.isfinite(tm)):
            raise InputError("not finite", field="TransformMatrix", source=src)
        direction = np.asarray(tm, dtype=np.float64).reshape(3, 3).T  # axis a's: column a
        info["transform_matrix"] = tm
    compressed = f.get("CompressedData", "False").lower() == "true"
    data_file = f["ElementDataFile"]
    if data_file.upper() == "LOCAL":
        data_path, start = Path(path), offset
    elif data_file.upper() == "LIST" or "%" in data_file:
        raise InputError("slice lists are not supported: give one data file",
                         field="ElementDataFile", source=src)
    else:
        data_path = sibling(path, data_file, src, "ElementDataFile")
        start = int(f.get("HeaderSize", "0"))
    h = Header(shape, dtype, spacing=spacing, origin=origin, info=info, direction=direction,
               private={"path": str(data_path), "start": start, "compressed": compressed})
    if not compressed:
        h.data_path = str(data_path)
        h.data_offset = os.path.getsize(data_path) - h.nbytes if start == -1 else start
    return h


def read(path, ctx: ReadContext, h: Header) -> np.ndarray:
    p = h.private
    with open(p["path"], "rb") as fh:
        if p["compressed"]:
            fh.seek(p["start"] if p["start"] >= 0 else 0)
            buf = read_capped(ZlibReader(fh), h.nbytes, ctx.source)
        else:
            fh.seek(h.data_offset)
            buf = read_capped(fh, h.nbytes, ctx.source, strict_end=False)
    return buffer_to_array(buf, h)


def write_metaimage(path, array: np.ndarray, spacing=(1.0, 1.0, 1.0), origin=(0.0, 0.0, 0.0),
                    *, compress: bool = False, data_file: str | None = None) -> None:
    """Write a (Z, Y, X) array as MetaImage. ``origin`` is our corner convention (the header
    gets the first voxel's centre). ``.mhd`` paths get their data in ``data_file`` (default: the
    same name with ``.raw``)."""
    import zlib

    a = np.ascontiguousarray(array)
    if a.dtype == bool:
        a = a.astype(np.uint8)
    name = _NAMES.get(a.dtype.str[1:])
    if name is None:
        raise ValueError(f"no MetaImage element type for {a.dtype}")
    centre = np.asarray(origin, float) + 0.5 * np.asarray(spacing, float)
    data = a.astype(a.dtype.newbyteorder("<"), copy=False).tobytes()
    if compress:
        data = zlib.compress(data)
    path = Path(path)
    detached = path.suffix.lower() == ".mhd"
    target = data_file or (path.with_suffix(".raw").name if detached else "LOCAL")
    lines = ["ObjectType = Image", "NDims = 3", "BinaryData = True",
             "BinaryDataByteOrderMSB = False", f"CompressedData = {compress}"]
    if compress:
        lines.append(f"CompressedDataSize = {len(data)}")
    lines += ["TransformMatrix = 1 0 0 0 1 0 0 0 1",
              "Offset = " + " ".join(repr(float(v)) for v in centre),
              "ElementSpacing = " + " ".join(repr(float(v)) for v in spacing),
              "DimSize = " + " ".join(str(n) for n in a.shape[::-1]),
              f"ElementType = {name}", f"ElementDataFile = {target}"]
    head = ("\n".join(lines) + "\n").encode("ascii")
    if detached:
        path.write_bytes(head)
        (path.parent / target).write_bytes(data)
    else:
        path.write_bytes(head + data)


register_reader("metaimage", [".mha", ".mhd"], peek=peek, read=read)
