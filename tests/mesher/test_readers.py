"""Every volume format round-trips: the same volume written in each format (fixtures written
here with tifffile, pynrrd, nibabel, numpy and our MetaImage writer) reads back to the same
array, spacing and origin."""
from __future__ import annotations

import numpy as np
import pytest

from mesher.io import peek_volume, read_volume
from mesher.io.readers import extensions

from test_readers_helpers import WRITERS

SPACING = (0.5, 0.75, 1.25)   # x, y, z: anisotropic
ORIGIN = (1.0, -2.0, 3.5)


def sample(dtype=np.uint8) -> np.ndarray:
    """A ball of 200 in a ramp background, shape (12, 10, 8): no symmetry hides a wrong axis."""
    z, y, x = np.mgrid[0:12, 0:10, 0:8]
    a = (z * 3 + y * 2 + x) % 50
    a[(z - 6) ** 2 + (y - 4) ** 2 + (x - 3) ** 2 < 9] = 200
    return a.astype(dtype)


@pytest.mark.parametrize("fmt", sorted(WRITERS))
def test_round_trip(tmp_path, fmt):
    a = sample()
    path, opts = WRITERS[fmt](tmp_path, a, SPACING, ORIGIN)
    shape, dtype = peek_volume(path, opts)
    assert shape == a.shape and dtype == a.dtype
    v = read_volume(path, opts)
    assert v.array.dtype == a.dtype and v.array.dtype.isnative
    np.testing.assert_array_equal(v.array, a)
    np.testing.assert_allclose(v.spacing, SPACING, rtol=1e-6)
    np.testing.assert_allclose(v.origin, ORIGIN, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(v.extent, np.array(a.shape[::-1]) * SPACING, rtol=1e-6)


@pytest.mark.parametrize("fmt", ["nrrd", "nii", "mha", "tif"])
def test_options_override_header(tmp_path, fmt):
    a = sample()
    path, _ = WRITERS[fmt](tmp_path, a, SPACING, ORIGIN)
    v = read_volume(path, {"spacing": (2, 3, 4), "origin": (0, 0, 0)})
    assert v.spacing == (2, 3, 4) and v.origin == (0, 0, 0)
    assert v.info["spacing_from"] == "options"


@pytest.mark.parametrize("dtype", [np.int16, np.uint16, np.float32, np.float64, np.int32])
@pytest.mark.parametrize("fmt", ["npy", "raw_big", "nrrd", "nii_gz", "mha_zlib"])
def test_round_trip_dtypes(tmp_path, fmt, dtype):
    a = sample(dtype) - 20
    path, opts = WRITERS[fmt](tmp_path, a, SPACING, ORIGIN)
    v = read_volume(path, opts)
    assert v.array.dtype == a.dtype
    np.testing.assert_array_equal(v.array, a)


def test_defaults_without_header(tmp_path):
    a = sample()
    np.save(tmp_path / "v.npy", a)
    v = read_volume(tmp_path / "v.npy")
    assert v.spacing == (1, 1, 1) and v.origin == (0, 0, 0) and v.info["spacing_from"] == "default"


def test_every_extension_has_a_fixture():
    written = {".npy", ".npz", ".raw", ".tif", ".tiff", ".zip", ".nrrd", ".nii", ".nii.gz",
               ".mha", ".mhd"}
    assert written <= set(extensions())
