"""Fixture writers: one volume written in every format the readers know (meshio's round-trip
helper pattern). Each writer takes (dir, array [z, y, x], spacing (x, y, z), origin (x, y, z))
and returns (path, options the reader needs). Header formats store the origin as the first
voxel's centre (origin + s/2)."""
from __future__ import annotations

import io
import random
import zipfile
from pathlib import Path

import nibabel as nib
import nrrd
import numpy as np
import tifffile

from mesher.io.readers.metaimage import write_metaimage


def _centre(spacing, origin):
    return np.asarray(origin, float) + 0.5 * np.asarray(spacing, float)


def w_npy(d: Path, a, s, o):
    p = d / "v.npy"
    np.save(p, a)
    return p, {"spacing": s, "origin": o}


def w_npz(d: Path, a, s, o):
    p = d / "v.npz"
    np.savez_compressed(p, other=np.zeros(3), volume=a)
    return p, {"spacing": s, "origin": o, "array": "volume"}


def w_raw(d: Path, a, s, o):
    p = d / "v.raw"
    a.tofile(p)
    return p, {"spacing": s, "origin": o, "shape": a.shape, "dtype": a.dtype.name}


def w_raw_big(d: Path, a, s, o):
    p = d / "v_be.raw"
    a.astype(a.dtype.newbyteorder(">")).tofile(p)
    return p, {"spacing": s, "origin": o, "shape": a.shape, "dtype": a.dtype.name,
               "byte_order": "big"}


def _imagej_tiff(a, s, target):
    tifffile.imwrite(target, a, imagej=True, resolution=(1 / s[0], 1 / s[1]),
                     metadata={"spacing": s[2], "unit": "um", "axes": "ZYX"})


def w_tif(d: Path, a, s, o):
    p = d / "v.tif"
    _imagej_tiff(a, s, p)
    return p, {"origin": o}


def w_tiff_deflate(d: Path, a, s, o):
    p = d / "v.tiff"
    tifffile.imwrite(p, a, compression="zlib", resolution=(1 / s[0], 1 / s[1]),
                     resolutionunit="CENTIMETER")
    return p, {"origin": o, "spacing": s}  # no slice distance in a plain TIFF: give it


def w_zip(d: Path, a, s, o):
    p = d / "slices.zip"
    names = [(f"stack/slice_{i}.tif", i) for i in range(a.shape[0])]
    random.Random(1).shuffle(names)  # natural order must come from the names
    with zipfile.ZipFile(p, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("stack/readme.txt", "not a slice")
        for name, i in names:
            buf = io.BytesIO()
            _imagej_tiff(a[i:i + 1], s, buf)
            zf.writestr(name, buf.getvalue())
    return p, {"origin": o}


def _nrrd(d, a, s, o, name, encoding):
    p = d / name
    header = {"space": "right-anterior-superior", "space directions": np.diag(s).astype(float),
              "space origin": _centre(s, o), "encoding": encoding}
    nrrd.write(str(p), a, header, index_order="C")
    return p, {}


def w_nrrd(d: Path, a, s, o):
    return _nrrd(d, a, s, o, "v.nrrd", "gzip")


def w_nrrd_raw(d: Path, a, s, o):
    return _nrrd(d, a, s, o, "v_raw.nrrd", "raw")


def _nifti(d, a, s, o, name):
    p = d / name
    aff = np.diag([*s, 1.0])
    aff[:3, 3] = _centre(s, o)
    nib.save(nib.Nifti1Image(np.asfortranarray(a.T), aff), str(p))
    return p, {}


def w_nii(d: Path, a, s, o):
    return _nifti(d, a, s, o, "v.nii")


def w_nii_gz(d: Path, a, s, o):
    return _nifti(d, a, s, o, "v.nii.gz")


def w_mha(d: Path, a, s, o):
    p = d / "v.mha"
    write_metaimage(p, a, s, o)
    return p, {}


def w_mha_zlib(d: Path, a, s, o):
    p = d / "vz.mha"
    write_metaimage(p, a, s, o, compress=True)
    return p, {}


def w_mhd(d: Path, a, s, o):
    p = d / "v.mhd"
    write_metaimage(p, a, s, o)
    return p, {}


WRITERS = {f.__name__[2:]: f for f in (w_npy, w_npz, w_raw, w_raw_big, w_tif, w_tiff_deflate,
                                       w_zip, w_nrrd, w_nrrd_raw, w_nii, w_nii_gz, w_mha,
                                       w_mha_zlib, w_mhd)}
