"""NIfTI-1/2 (``.nii``, ``.nii.gz``) via nibabel. The header is read first (nibabel loads images
lazily); the data are read by nibabel, which reads exactly the bytes the header promises, also
from a gzip stream.

NIfTI arrays are (x, y, z) with x fastest, i.e. the same memory as our (z, y, x): the data are
handed over as a transposed view, without a copy. Spacing: the header's zooms; origin: the
affine's translation is the first voxel's centre, our origin its corner (t - s/2). Rotations and
flips in the affine are not applied (recorded in ``info``)."""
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
    origin = None
    aff = img.affine
    if aff is not None:
        origin = tuple(float(v) for v in np.asarray(aff[:3, 3]) - 0.5 * np.array(spacing))
        lin = np.asarray(aff[:3, :3])
        if not np.allclose(lin, np.diag(spacing)):
            info["affine_ignored"] = np.asarray(aff).round(9).tolist()
    slope, inter = hdr.get_slope_inter()
    if (slope not in (None, 1.0) and not np.isnan(slope)) or (inter not in (None, 0.0) and not np.isnan(inter)):
        info["scaled"] = {"slope": float(slope if slope is not None else 1.0),
                          "inter": float(inter if inter is not None else 0.0)}
    h = Header(shape, dtype, spacing=spacing, origin=origin, info=info)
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
    a = a.reshape(tuple(int(n) for n in img.shape[:a.ndim]) if a.ndim else a.shape)
    a = np.squeeze(a) if a.ndim > 3 else a
    if a.ndim == 2:
        a = a[:, :, None]
    return native(np.ascontiguousarray(a.T).reshape(h.shape))


register_reader("nifti", [".nii", ".nii.gz"], peek=peek, read=read)
