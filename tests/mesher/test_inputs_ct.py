"""Real X-ray CT scans (tests/data/ct, README there): the voxel fractions and components
the README states, under the documented inside rules; physical extents = shape x spacing."""
from __future__ import annotations

import numpy as np
import pytest

from mesher.io import load_domain, peek_volume, read_volume

BELOW_127 = {"threshold": 127, "phase": "below"}
OTSU_BELOW = {"threshold": "otsu", "phase": "below"}
KETTON_RAW = {"shape": (128, 128, 128), "dtype": "uint8"}


def test_berea_tif(ct_dir):
    p = ct_dir / "berea_128.tif"
    assert peek_volume(p) == ((128, 128, 128), np.dtype(np.uint8))
    dom = load_domain(p, {**BELOW_127, "keep_largest": True})
    isl = dom.info["islands"]
    assert isl["components"] == 99                                   # README: 99 pore components
    before = dom.info["voxel_fraction"] + isl["voxels_removed"] / 128 ** 3
    assert before == pytest.approx(0.201, abs=0.0005)                # README: pore fraction 0.201
    assert dom.info["voxel_fraction"] / before == pytest.approx(0.96, abs=0.005)  # largest 96 %
    assert dom.box == ((0, 0, 0), (128, 128, 128))


def test_ketton_raw(ct_dir):
    p = ct_dir / "ketton_128x128x128_uint8.raw"
    s = (2.0, 2.0, 2.0)
    dom = load_domain(p, {**BELOW_127, **KETTON_RAW, "spacing": s, "min_component_voxels": 1})
    assert dom.info["voxel_fraction"] == pytest.approx(0.134, abs=0.0005)  # README: 0.134
    assert dom.info["islands"]["components"] == 233                  # README: 233 components
    lo, hi = dom.box
    assert np.allclose(np.subtract(hi, lo), [256, 256, 256])         # shape x spacing


def test_fiberform_otsu(ct_dir):
    p = ct_dir / "fiberform_100.tif"
    s = (1.3, 1.3, 1.3)                                              # README: voxel 1.3 um
    dom = load_domain(p, {**OTSU_BELOW, "spacing": s})
    assert dom.info["voxel_fraction"] == pytest.approx(0.846, abs=0.0005)  # README: Otsu 0.846
    lo, hi = dom.box
    assert np.allclose(np.subtract(hi, lo), [130, 130, 130])
    v = read_volume(p, {"spacing": s})
    assert v.extent == pytest.approx((130, 130, 130))


def test_soil_npy_otsu(ct_dir):
    p = ct_dir / "soil_100x128x128.npy"
    s = (0.5, 0.25, 1.0)  # anisotropic on purpose
    dom = load_domain(p, {**OTSU_BELOW, "spacing": s})
    t = dom.info["threshold_otsu"]
    # README: "Otsu threshold about 128", pore fraction "about 0.49"; scikit-image's Otsu of
    # this crop is 121 with 45 % of the voxels at or below it
    assert abs(t - 128) < 10
    assert dom.info["voxel_fraction"] == pytest.approx(0.49, abs=0.05)
    lo, hi = dom.box
    assert np.allclose(np.subtract(hi, lo), [128 * 0.5, 128 * 0.25, 100 * 1.0])


def test_berea_400_zip_peek_only(berea_400_zip):
    """The whole Berea volume: a zip holding one multi-page TIFF; the header says 400^3 and a
    small max_voxels refuses it before any slice is decoded."""
    from mesher.errors import LimitError

    import tracemalloc

    p = berea_400_zip
    tracemalloc.start()
    try:
        assert peek_volume(p) == ((400, 400, 400), np.dtype(np.uint8))
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 8 << 20  # header only: a 64 MB volume, a few MB of inflate buffers
    with pytest.raises(LimitError) as e:
        read_volume(p, max_voxels=300 ** 3)
    assert e.value.limit == "max_voxels" and e.value.value == 400 ** 3
    assert "berea_400.zip" in str(e.value)
    with pytest.raises(LimitError) as e:  # the archive's declared size alone is over the cap
        read_volume(p, max_voxels=100 ** 3)
    assert e.value.field == "archive"


def test_berea_400_zip_reads_whole(berea_400_zip):
    """The zip holding one 400-page TIFF reads to the README's pore fraction 0.1965."""
    v = read_volume(berea_400_zip)
    assert v.array.shape == (400, 400, 400) and v.array.dtype == np.uint8
    assert np.count_nonzero(v.array <= 127) / v.array.size == pytest.approx(0.1965, abs=0.00005)
