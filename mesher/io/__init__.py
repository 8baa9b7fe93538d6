"""Reading inputs: voxel volumes in the formats labs use (``mesher.io.readers``, one module per
format) and CSG specs (``.json``), turned into a meshable ``Domain``.

Safety (issue 4 item 5): every reader parses the header first; the header's voxel count is
checked against ``max_voxels`` and its byte count against the file before any voxel data are
read or allocated; compressed streams are inflated with a cap; ``.npy``/``.npz`` are never
unpickled. Every refusal is an :class:`~mesher.errors.InputError` (or ``LimitError``) naming the
file and the field.
"""
from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Optional

import numpy as np
from pydantic import ValidationError

from ..errors import InputError, LimitError
from ..options import MeshOptions
from .readers import ReadContext, reader_for
from .readers._base import check_data_size, check_header
from .volume import Volume, choose_rule, rule_mask

__all__ = ["DEFAULT_MAX_VOXELS", "MAX_CSG_BYTES", "Volume", "read_volume", "peek_volume",
           "load_domain", "volume_domain", "choose_rule", "rule_mask"]

#: Largest volume read by default: 2**28 voxels (e.g. 645^3; a 400^3 scan is 2**26). The service
#: passes its own BCCMESH_MAX_VOXELS setting as ``max_voxels``.
DEFAULT_MAX_VOXELS = 1 << 28

#: Largest CSG spec file (a pack of 10^6 spheres is about 60 MB of JSON).
MAX_CSG_BYTES = 128 << 20


def _options(options) -> MeshOptions:
    if options is None:
        return MeshOptions()
    if isinstance(options, MeshOptions):
        return options
    try:
        return MeshOptions.model_validate(options)
    except ValidationError as e:
        err = e.errors(include_url=False)[0]
        field = ".".join(str(p) for p in err.get("loc", ())) or "options"
        raise InputError(err.get("msg", "invalid"), field=field) from None


def _context(path, options, max_voxels) -> tuple[Path, ReadContext]:
    path = Path(path)
    source = path.name
    if not path.is_file():
        raise InputError("no such file", field="path", source=source)
    mv = DEFAULT_MAX_VOXELS if max_voxels is None else int(max_voxels)
    return path, ReadContext(_options(options), source, mv)


def _peek(path, ctx: ReadContext):
    reader = reader_for(path, ctx.source)
    h = reader.peek(path, ctx)
    check_header(h, ctx.source, ctx.max_voxels)
    check_data_size(h, ctx.source)
    return reader, h


def peek_volume(path, options=None, *, max_voxels: Optional[int] = None
                ) -> tuple[tuple[int, int, int], np.dtype]:
    """(shape (Z, Y, X), dtype) from the file's header only; raises what :func:`read_volume`
    would raise before reading data (unknown format, bad header, too many voxels, a file shorter
    than its header promises, an unsupported dtype)."""
    path, ctx = _context(path, options, max_voxels)
    _, h = _peek(path, ctx)
    return h.shape, np.dtype(h.dtype).newbyteorder("=")


def read_volume(path, options=None, *, max_voxels: Optional[int] = None) -> Volume:
    """The volume in a file: array [z, y, x] (native byte order), spacing and origin (x, y, z).
    Spacing/origin: the ``spacing``/``origin`` options when given, else the file header's, else
    1 and 0."""
    path, ctx = _context(path, options, max_voxels)
    reader, h = _peek(path, ctx)
    try:
        a = reader.read(path, ctx, h)
    except MemoryError:
        raise LimitError(f"not enough memory for {h.nbytes} bytes of voxels", limit="memory",
                         value=h.nbytes, source=ctx.source) from None
    if tuple(a.shape) != tuple(h.shape):  # a reader bug, not a user error; never mesh it
        raise InputError(f"read shape {a.shape} differs from the header's {h.shape}",
                         field="data", source=ctx.source)
    o = ctx.options
    info = {"source": ctx.source, "format": reader.name, "shape": list(h.shape),
            "dtype": a.dtype.name, **h.info}
    if o.spacing is not None:
        spacing, info["spacing_from"] = tuple(float(v) for v in o.spacing), "options"
    elif h.spacing is not None:
        spacing, info["spacing_from"] = tuple(float(v) for v in h.spacing), "header"
    else:
        spacing, info["spacing_from"] = (1.0, 1.0, 1.0), "default"
    if o.origin is not None:
        origin, info["origin_from"] = tuple(float(v) for v in o.origin), "options"
    elif h.origin is not None:
        origin, info["origin_from"] = tuple(float(v) for v in h.origin), "header"
    else:
        origin, info["origin_from"] = (0.0, 0.0, 0.0), "default"
    if min(spacing) <= 0 or not all(np.isfinite(spacing)) or not all(np.isfinite(origin)):
        raise InputError(f"spacing {spacing} / origin {origin} must be finite, spacing > 0",
                         field="spacing", source=ctx.source)
    info["spacing"], info["origin"] = list(spacing), list(origin)
    return Volume(a, spacing, origin, info)  # type: ignore[arg-type]


def volume_domain(vol: Volume, options=None, *, source: Optional[str] = None, own: bool = False):
    """A ``VoxelDomain`` from a volume: preprocessing (crop, Gaussian), inside rule, islands.
    With ``own`` the volume's array may be changed in place."""
    from ..preprocess import preprocess

    o = _options(options)
    source = source or vol.info.get("source")
    vol, rule, mask = preprocess(vol, o, source, own=own)
    del mask
    from ..domain import InsideRule, VoxelDomain
    try:
        domain = VoxelDomain(np.ascontiguousarray(vol.array), spacing=vol.spacing,
                             origin=vol.origin, rule=InsideRule(**rule))
    except InputError as e:
        raise InputError(e.detail, field=e.field, source=source) from None
    for k, v in vol.info.items():  # the domain's own entries (shape after crop, rule) win
        domain.info.setdefault(k, v)
    return domain


def load_csg(path, source: str):
    from ..domain import CsgDomain

    size = os.path.getsize(path)
    if size > MAX_CSG_BYTES:
        raise LimitError(f"the CSG spec has {size} bytes, more than {MAX_CSG_BYTES}",
                         limit="max_csg_bytes", value=size, field="spec", source=source)
    try:
        text = Path(path).read_text(encoding="utf-8")
        spec = json.loads(text)
    except UnicodeDecodeError:
        raise InputError("not UTF-8 text", field="spec", source=source) from None
    except json.JSONDecodeError as e:
        raise InputError(f"not valid JSON: {e.msg} at line {e.lineno} column {e.colno}",
                         field="spec", source=source) from None
    try:
        domain = CsgDomain(spec)
    except InputError as e:
        raise InputError(e.detail, field=e.field, source=source) from None
    domain.info.setdefault("source", source)
    return domain


def load_domain(path, options=None, *, max_voxels: Optional[int] = None):
    """The domain in a file: ``.json`` is a CSG spec (``mesher.csg``), anything else a volume
    read by :func:`read_volume` with its inside rule and preprocessing applied."""
    p = Path(path)
    if p.name.lower().endswith(".json"):
        if not p.is_file():
            raise InputError("no such file", field="path", source=p.name)
        return load_csg(p, p.name)
    o = _options(options)
    vol = read_volume(p, o, max_voxels=max_voxels)
    return volume_domain(vol, o, source=p.name, own=True)
