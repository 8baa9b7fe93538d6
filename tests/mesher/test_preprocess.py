"""Preprocessing: islands dropped under every inside rule (and made definitely
outside for the indicator), crop with the origin shifted, Gaussian pre-filter of noisy grey data;
what was removed is recorded in info."""
from __future__ import annotations

import numpy as np
import pytest

from mesher.errors import InputError
from mesher.io import Volume, load_domain, rule_mask, volume_domain
from mesher.preprocess import crop, preprocess
from mesher.options import MeshOptions

S = (1.0, 1.0, 1.0)


def islands() -> np.ndarray:
    """A 10^3 block (1000 voxels), a 3^3 cube (27), a 2x2x1 speck (4) and a single voxel that
    touches the block only along an edge (face connectivity: a separate component)."""
    m = np.zeros((24, 24, 24), bool)
    m[2:12, 2:12, 2:12] = True
    m[15:18, 15:18, 15:18] = True
    m[20:22, 3:5, 20] = True
    m[12, 12, 5] = True          # edge-adjacent to the block: not face-connected
    return m


def encode(m: np.ndarray, kind: str):
    """The same inside set under each inside rule."""
    if kind == "bool":
        return m.copy(), {}
    if kind == "below":
        return np.where(m, 20, 200).astype(np.uint8), {"threshold": 100, "phase": "below"}
    if kind == "above":
        return np.where(m, 3000, 100).astype(np.int16), {"threshold": 1000, "phase": "above"}
    if kind == "interval":
        return np.where(m, 0.5, np.where(np.indices(m.shape)[0] % 2, -2.0, 2.0)), \
            {"interval": (0.0, 1.0)}
    if kind == "labels":
        return np.where(m, 4, np.indices(m.shape)[1] % 3).astype(np.int32), {"labels": [4]}
    if kind == "level_set":
        return np.where(m, -1.0, 1.0).astype(np.float32), {"level_set": True}
    raise ValueError(kind)


@pytest.mark.parametrize("kind", ["bool", "below", "above", "interval", "labels", "level_set"])
def test_keep_largest_under_every_rule(kind):
    m = islands()
    a, opts = encode(m, kind)
    dom = volume_domain(Volume(a, S, (0, 0, 0)), {**opts, "keep_largest": True}, own=True)
    isl = dom.info["islands"]
    assert isl["components"] == 4 and isl["components_removed"] == 3
    assert isl["voxels_removed"] == 27 + 4 + 1
    kept = np.zeros_like(m)
    kept[2:12, 2:12, 2:12] = True
    np.testing.assert_array_equal(dom.inside_voxels(), kept)
    assert dom.info["voxel_fraction"] == pytest.approx(1000 / m.size)
    # removed voxels are definitely outside for the indicator, at and between voxel centres
    pts = np.array([[16.5, 16.5, 16.5], [16.0, 16.0, 16.0], [20.5, 3.5, 20.5], [5.5, 12.5, 12.5]])
    assert np.all(np.asarray(dom.indicator().values(pts)) > 0)
    assert np.asarray(dom.indicator().values(np.array([[6.0, 6.0, 6.0]])))[0] < 0


def test_min_component_voxels():
    a, opts = encode(islands(), "below")
    dom = volume_domain(Volume(a, S, (0, 0, 0)), {**opts, "min_component_voxels": 5}, own=True)
    assert dom.info["islands"]["components_removed"] == 2        # the speck and the voxel
    assert np.count_nonzero(dom.inside_voxels()) == 1027
    with pytest.raises(InputError) as e:
        volume_domain(Volume(a, S, (0, 0, 0)), {**opts, "min_component_voxels": 5000})
    assert e.value.field == "min_component_voxels"


def test_islands_in_place_without_copy_and_copy_when_not_owned():
    a, opts = encode(islands(), "below")
    o = MeshOptions(**opts, keep_largest=True)
    keep = a.copy()
    vol, _, _ = preprocess(Volume(a, S, (0, 0, 0), {}), o, own=False)
    np.testing.assert_array_equal(a, keep)                        # caller's data untouched
    assert not np.shares_memory(vol.array, a)
    vol, _, _ = preprocess(Volume(a, S, (0, 0, 0), {}), o, own=True)
    assert vol.array is a and not np.array_equal(a, keep)         # changed in place


def test_crop_shifts_the_origin():
    a = np.arange(10 * 12 * 14, dtype=np.uint16).reshape(10, 12, 14)
    s, o = (0.5, 2.0, 3.0), (10.0, 20.0, 30.0)
    v = crop(Volume(a, s, o, {}), (2, 7, 3, 12, 0, 4))
    np.testing.assert_array_equal(v.array, a[2:7, 3:12, 0:4])
    assert v.origin == (10.0, 20.0 + 3 * 2.0, 30.0 + 2 * 3.0)
    assert v.info["crop"]["shape_before"] == [10, 12, 14]
    dom = volume_domain(Volume(a, s, o), {"threshold": 500, "phase": "above",
                                          "crop": (2, 7, 3, 12, 0, 4)})
    assert dom.box[0] == pytest.approx((10.0, 26.0, 36.0))
    assert dom.box[1] == pytest.approx((10.0 + 4 * 0.5, 26.0 + 9 * 2.0, 36.0 + 5 * 3.0))
    for bad in [(0, 11, 0, 12, 0, 14), (5, 5, 0, 12, 0, 14), (-1, 3, 0, 12, 0, 14)]:
        with pytest.raises(InputError) as e:
            volume_domain(Volume(a, s, o), {"threshold": 5, "phase": "above", "crop": bad})
        assert e.value.field == "crop"


def test_crop_from_a_file(tmp_path):
    a = np.zeros((16, 16, 16), np.uint8)
    a[4:8, 4:8, 4:8] = 255
    np.save(tmp_path / "c.npy", a)
    dom = load_domain(tmp_path / "c.npy", {"threshold": 127, "phase": "above",
                                           "crop": (4, 12, 0, 16, 2, 10), "spacing": (1, 1, 2)})
    assert dom.box == ((2.0, 0.0, 8.0), (10.0, 16.0, 24.0))
    assert dom.info["crop"]["z"] == [4, 12]
    assert dom.info["voxel_fraction"] == pytest.approx(64 / (8 * 16 * 8))


def test_gaussian_prefilter_cleans_noisy_grey_data():
    rng = np.random.default_rng(7)
    z, y, x = np.indices((40, 40, 40)) + 0.5
    ball = (x - 20) ** 2 + (y - 20) ** 2 + (z - 20) ** 2 <= 10 ** 2
    grey = np.clip(np.where(ball, 80.0, 170.0) + rng.normal(0, 45, ball.shape), 0, 255)
    grey = grey.astype(np.uint8)
    opts = {"threshold": 125, "phase": "below"}
    noisy = volume_domain(Volume(grey, S, (0, 0, 0)), opts)
    clean = volume_domain(Volume(grey, S, (0, 0, 0)), {**opts, "gaussian_sigma": 1.5})
    err = lambda d: np.count_nonzero(d.inside_voxels() != ball) / ball.size  # noqa: E731
    assert err(noisy) > 0.1 and err(clean) < 0.005
    assert clean.info["gaussian_sigma"] == 1.5
    with pytest.raises(InputError) as e:
        volume_domain(Volume(ball, S, (0, 0, 0)), {"gaussian_sigma": 1.0})
    assert e.value.field == "gaussian_sigma"
    with pytest.raises(InputError) as e:
        volume_domain(Volume(grey, S, (0, 0, 0)), {"labels": [1], "gaussian_sigma": 1.0})
    assert e.value.field == "gaussian_sigma"


def test_rule_mask_matches_the_domain():
    a, opts = encode(islands(), "labels")
    dom = volume_domain(Volume(a, S, (0, 0, 0)), opts)
    rule = {"kind": "labels", "labels": [4]}
    np.testing.assert_array_equal(rule_mask(a, rule), dom.inside_voxels())
