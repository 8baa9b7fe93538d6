"""NIfTI-1/2 (``.nii``, ``.nii.gz``) via nibabel. The header is read first (nibabel loads images
lazily); the data are read by nibabel, which reads exactly the bytes the header promises, also
from a gzip stream.

NIfTI arrays are (x, y, z) with x fastest, i.e. the same memory as our (z, y, x): the data are
handed over as a transposed view, without a copy. With a qform or sform (nibabel's ``affine``,
world = A (i, j, k, 1)): spacing is the lengths of A's columns (the zooms), the direction its
columns divided by them, origin the translation (the first voxel's centre) minus s/2. Without
either (NIfTI "method 1") the header has no orientation and no origin: spacing the zooms."""
from __future__ import annotations

import gzip
import os
import zlib

import nibabel as nib
import numpy as np

from ...errors import InputError
from . import register_reader
from ._base import Header, ReadContext, as_shape3, check_dtype, native


def _load(path, ctx):
    try:
        return nib.load(str(path), mmap=False)
    except (nib.filebasedimages.ImageFileError, ValueError, OSError, EOFError,
            zlib.error, gzip.BadGzipFile) as e:
        raise InputError(f"not a readable NIfTI file ({str(e).splitlines()[0][:120]})",
                         field="header", source=ctx.source) from None


def peek(path, ctx: ReadContext) -> Header:
    img = _load(path, ctx)
    hdr = img.header
    shape = as_shape3(tuple(img.shape)[::-1], ctx.source)
    dtype = check_dtype(hdr.get_data_dtype(), ctx.source)
    zooms = [float(z) for z in hdr.get_zooms()[:3]]
    zooms += [1.0] * (3 - len(zooms))
    info = {}
    spacing = tuple(z if z > 0 else 1.0 for z in zooms)
    origin = direction = None
    codes = [int(hdr[k]) for k in ("qform_code", "sform_code") if k in hdr]
    aff = img.affine
    if aff is not None and any(codes):
        aff = np.asarray(aff, dtype=np.float64)
        lin = aff[:3, :3]
        lengths = np.linalg.norm(lin, axis=0)
        if np.all(lengths > 0) and np.all(np.isfinite(aff)):
            spacing = tuple(float(v) for v in lengths)
            direction = lin / lengths
        origin = tuple(float(v) for v in aff[:3, 3] - 0.5 * np.array(spacing))
        # 9 significant digits (a float32 header holds about 7), not 9 decimals: at a spacing
        # of 1e-9 the decimals would round the affine's lengths away
        info["affine"] = [[float(f"{v:.9g}") for v in row] for row in aff]
    slope, inter = hdr.get_slope_inter()
    if (slope not in (None, 1.0) and not np.isnan(slope)) or (inter not in (None, 0.0) and not np.isnan(inter)):
        info["scaled"] = {"slope": float(slope if slope is not None else 1.0),
                          "inter": float(inter if inter is not None else 0.0)}
    h = Header(shape, dtype, spacing=spacing, origin=origin, info=info, direction=direction)
    if not str(path).lower().endswith(".gz"):
        h.data_path, h.data_offset = str(path), int(hdr.get_data_offset())
    return h


def read(path, ctx: ReadContext, h: Header) -> np.ndarray:
    img = _load(path, ctx)
    try:
        a = np.asanyarray(img.dataobj)
    except (OSError, ValueError, EOFError, zlib.error, gzip.BadGzipFile) as e:
        raise InputError(f"cannot read the voxel data ({str(e).splitlines()[0][:120]})",
                         field="data", source=ctx.source) from None
    # (x, y, z[, 1...]) with x fastest: its transpose is C-contiguous (z, y, x), no copy
    return native(np.ascontiguousarray(a.T).reshape(h.shape))


register_reader("nifti", [".nii", ".nii.gz"], peek=peek, read=read)
