"""Voxel indicator: the voxel conventions of docs/design.md §3 (centre values, extents, anisotropic
spacing), trilinear interpolation, every inside rule, conservative box classification, no copy of
the array, and bad volume input."""
from __future__ import annotations

import math

import numpy as np
import pytest

from mesher import InputError, _core
from mesher.domain import InsideRule, VoxelDomain

SPACING = (0.5, 1.25, 2.0)
ORIGIN = (-1.0, 3.0, 0.25)


def centres(shape, spacing=SPACING, origin=ORIGIN):
    """Physical centres of every voxel of an array [z, y, x], as (nz, ny, nx, 3) in x y z."""
    nz, ny, nx = shape
    z, y, x = np.meshgrid(np.arange(nz), np.arange(ny), np.arange(nx), indexing="ij")
    return np.stack([origin[0] + (x + 0.5) * spacing[0], origin[1] + (y + 0.5) * spacing[1],
                     origin[2] + (z + 0.5) * spacing[2]], -1)


def rows(a):
    return np.ascontiguousarray(np.asarray(a, dtype=float).reshape(-1, 3))


def smooth_noise(shape, seed, lo=0, hi=255, dtype=np.uint8, sigma=2.0):
    from scipy.ndimage import gaussian_filter
    f = gaussian_filter(np.random.default_rng(seed).random(shape), sigma)
    f = (f - f.min()) / (f.max() - f.min())
    return (lo + f * (hi - lo)).astype(dtype)


# --- conventions --------------------------------------------------------------------------------

@pytest.mark.parametrize("dtype", ["uint8", "uint16", "int16", "float32", "float64", "bool",
                                   "int8", "int32", "uint32", "int64", "uint64"])
def test_voxel_value_sits_at_its_centre_and_extents_are_shape_times_spacing(dtype):
    rng = np.random.default_rng(1)
    a = rng.integers(0, 2 if dtype == "bool" else 100, size=(5, 6, 7)).astype(dtype)
    rule = InsideRule("bool") if dtype == "bool" else InsideRule("threshold", threshold=50, phase="above")
    d = VoxelDomain(a, SPACING, ORIGIN, rule)
    assert d.box == (ORIGIN, (ORIGIN[0] + 7 * 0.5, ORIGIN[1] + 6 * 1.25, ORIGIN[2] + 5 * 2.0))
    assert d.voxel_size == 0.5 and d.indicator().voxel_size == 0.5
    assert d.default_sizes() == (4.0, 0.5)
    s = d.indicator().samples(rows(centres(a.shape)))
    np.testing.assert_array_equal(s, a.astype(float).ravel())
    assert np.shares_memory(d.array, a)  # kept in its own dtype, not copied


def test_trilinear_is_exact_on_a_linear_field_and_clamped_outside_the_centres():
    shape = (6, 7, 9)
    c = centres(shape)
    lin = lambda p: 0.3 * p[..., 0] - 1.7 * p[..., 1] + 0.45 * p[..., 2] + 2.0  # noqa: E731
    a = lin(c)
    ind = VoxelDomain(a, SPACING, ORIGIN, InsideRule("level_set")).indicator()
    lo, hi = c[0, 0, 0], c[-1, -1, -1]
    rng = np.random.default_rng(2)
    p = rng.uniform(lo, hi, size=(5000, 3))
    np.testing.assert_allclose(ind.samples(rows(p)), lin(p), atol=1e-12)
    np.testing.assert_allclose(ind.values(rows(p)), lin(p), atol=1e-12)  # level set: value = v
    # in the outer half voxel (and beyond) the value is that of the nearest centre plane
    box_lo, box_hi = np.array(ORIGIN), np.array(ORIGIN) + np.array(SPACING) * [9, 7, 6]
    q = rng.uniform(box_lo - 1.0, box_hi + 1.0, size=(5000, 3))
    np.testing.assert_allclose(ind.samples(rows(q)), lin(np.clip(q, lo, hi)), atol=1e-12)


def test_trilinear_between_two_voxels_and_single_voxel_axes():
    a = np.zeros((1, 1, 2), np.float32)
    a[0, 0, 1] = 1.0
    ind = VoxelDomain(a, (1, 1, 1), (0, 0, 0), InsideRule("threshold", threshold=0.5, phase="above")).indicator()
    x = np.linspace(0, 2, 21)
    p = rows(np.stack([x, np.full_like(x, 0.3), np.full_like(x, 0.9)], 1))
    np.testing.assert_allclose(ind.samples(p), np.clip(x - 0.5, 0, 1), atol=1e-7)
    np.testing.assert_allclose(ind.values(p), 0.5 - np.clip(x - 0.5, 0, 1), atol=1e-7)


def test_half_floats_and_foreign_byte_order_are_converted_once():
    a = np.arange(60, dtype=">u2").reshape(3, 4, 5)
    d = VoxelDomain(a, rule=InsideRule("threshold", threshold=29.5, phase="above"))
    assert d.array.dtype == np.uint16 and d.voxel_fraction() == 0.5
    np.testing.assert_array_equal(d.indicator().samples(rows(centres(a.shape, (1, 1, 1), (0, 0, 0)))),
                                  np.arange(60))
    h = np.linspace(-1, 1, 60, dtype=np.float16).reshape(3, 4, 5)
    dh = VoxelDomain(h, rule=InsideRule("level_set"))
    assert dh.array.dtype == np.float32 and dh.voxel_fraction() == 0.5


def test_array_is_shared_not_copied():
    a = np.zeros((4, 4, 4), np.uint16)
    d = VoxelDomain(a, rule=InsideRule("threshold", threshold=10, phase="above"))
    p = rows([[1.5, 1.5, 1.5]])
    # v >= 10 on integers is v >= 9.5 (resolve_inside_rule): the indicator is 9.5 - v
    assert d.rule.threshold == 9.5 and d.indicator().values(p)[0] == 9.5
    a[1, 1, 1] = 30  # the indicator reads the caller's array
    assert d.indicator().values(p)[0] == -20.5
    # read-only and memory-mapped arrays are read in place
    ro = np.arange(64, dtype=np.int16).reshape(4, 4, 4)
    ro.flags.writeable = False
    dr = VoxelDomain(ro, rule=InsideRule("threshold", threshold=31.5, phase="above"))
    assert np.shares_memory(dr.array, ro) and dr.voxel_fraction() == 0.5
    # a non-contiguous view works in place too
    big = np.arange(8 * 8 * 8, dtype=np.float64).reshape(8, 8, 8)
    view = big[::2, 1::2, ::-1]
    dv = VoxelDomain(view, rule=InsideRule("level_set"))
    assert np.shares_memory(dv.array, big)
    np.testing.assert_array_equal(dv.indicator().samples(rows(centres(view.shape, (1, 1, 1), (0, 0, 0)))),
                                  view.ravel())


# --- inside rules ------------------------------------------------------------------------------

def test_every_inside_rule_at_voxel_centres():
    a = smooth_noise((12, 13, 14), seed=3)
    c = rows(centres(a.shape))
    v = a.astype(float).ravel()
    # on integer data the bounds move to the half-integers that classify every voxel the same
    # way (resolve_inside_rule): v >= 120 is v >= 119.5, v <= 120 is v <= 120.5
    cases = [
        (InsideRule("threshold", threshold=120, phase="above"), v >= 120, 119.5 - v),
        (InsideRule("threshold", threshold=120, phase="below"), v <= 120, v - 120.5),
        (InsideRule("interval", lo=80, hi=160), (v >= 80) & (v <= 160), np.maximum(79.5 - v, v - 160.5)),
        (InsideRule("level_set"), v <= 0, v),
    ]
    for rule, inside, value in cases:
        d = VoxelDomain(a, SPACING, ORIGIN, rule)
        got = d.indicator().values(c)
        np.testing.assert_allclose(got, value, atol=1e-9)
        assert d.voxel_fraction() == pytest.approx(inside.mean())
    b = a > 120
    d = VoxelDomain(b, SPACING, ORIGIN)  # booleans need no rule
    assert d.rule.kind == "bool"
    np.testing.assert_array_equal(d.indicator().values(c) < 0, b.ravel())


def test_labels_are_nearest_voxel_not_interpolated():
    rng = np.random.default_rng(4)
    a = rng.integers(0, 5, size=(6, 7, 8)).astype(np.int16)
    d = VoxelDomain(a, SPACING, ORIGIN, InsideRule("labels", labels=(1, 3)))
    # any point in voxel (i, j, k)'s cube is inside iff its label is 1 or 3
    i, j, k = rng.integers(0, 6, 3000), rng.integers(0, 7, 3000), rng.integers(0, 8, 3000)
    f = rng.uniform(0.001, 0.999, size=(3000, 3))
    p = np.array(ORIGIN) + (np.stack([k, j, i], 1) + f) * SPACING
    want = np.isin(a[i, j, k], [1, 3])
    np.testing.assert_array_equal(d.indicator().values(rows(p)) < 0, want)
    assert d.voxel_fraction() == pytest.approx(np.isin(a, [1, 3]).mean())
    # float labels and wide integer labels go through the sorted set, not the lookup table
    d32 = VoxelDomain(a.astype(np.int32), SPACING, ORIGIN, InsideRule("labels", labels=[3, 1]))
    np.testing.assert_array_equal(d32.indicator().values(rows(p)) < 0, want)


def test_otsu_threshold_is_resolved_and_reported():
    noise = np.random.default_rng(9).integers(-5, 6, size=(10, 10, 10))
    a = np.where(np.arange(10) >= 5, 200, 20)[None, None, :] + noise
    a = a.astype(np.uint8)
    d = VoxelDomain(a, rule=InsideRule("threshold", threshold="otsu", phase="above"))
    assert 20 <= d.info["threshold_otsu"] < 195
    assert d.voxel_fraction() == 0.5
    d = VoxelDomain(a, rule=InsideRule("threshold", threshold="otsu", phase="below"))
    assert d.voxel_fraction() == 0.5


def test_level_set_of_a_sphere_has_the_sphere_volume():
    n, h = 64, 1.0 / 64
    c = centres((n, n, n), (h, h, h), (0, 0, 0))
    sdf = (np.linalg.norm(c - 0.5, axis=-1) - 0.3).astype(np.float32)
    ind = VoxelDomain(sdf, (h, h, h), (0, 0, 0), InsideRule("level_set")).indicator()
    p = np.random.default_rng(5).random((1_000_000, 3))
    frac = np.count_nonzero(ind.values(p) < 0) / len(p)
    assert frac == pytest.approx(4 / 3 * math.pi * 0.3 ** 3, rel=0.01)


# --- classify_box is conservative ------------------------------------------------------------

@pytest.mark.parametrize("rule", [
    InsideRule("threshold", threshold=127, phase="above"),
    InsideRule("threshold", threshold=127, phase="below"),
    InsideRule("interval", lo=40, hi=127),
    InsideRule("labels", labels=(2,)),
], ids=["above", "below", "interval", "labels"])
def test_classify_box_never_says_inside_or_outside_for_a_crossed_box(rule):
    rng = np.random.default_rng(6)
    a = smooth_noise((40, 36, 32), seed=7, sigma=3.0)
    if rule.kind == "labels":
        a = (a // 64).astype(np.uint8)  # labels 0..3 in blobs
    d = VoxelDomain(a, SPACING, ORIGIN, rule)
    ind = d.indicator()
    lo_b, hi_b = np.array(d.box[0]), np.array(d.box[1])
    u = np.linspace(0, 1, 6)
    grid = np.stack(np.meshgrid(u, u, u, indexing="ij"), -1).reshape(-1, 3)
    counts = {1: 0, 2: 0, 3: 0}
    for t in range(1500):
        size = np.array(SPACING) * rng.uniform(0.2, 6 if t % 3 else 20, 3)
        lo = rng.uniform(lo_b - 1, hi_b - size + 1)
        hi = lo + size
        cls = ind.classify_box(tuple(lo), tuple(hi))
        counts[cls] += 1
        if cls == _core.BOX_MIXED:
            continue
        pts = rows(lo + np.concatenate([grid, rng.random((200, 3))]) * size)
        v = ind.values(pts)
        if cls == _core.BOX_INSIDE:
            assert np.all(v < 0), (lo, hi)
        else:
            assert cls == _core.BOX_OUTSIDE and np.all(v > 0), (lo, hi)
    assert counts[1] > 30 and counts[2] > 30 and counts[3] > 30, counts


@pytest.mark.parametrize("dtype", ["uint8", "int16", "float32"])
@pytest.mark.parametrize("layout", ["contiguous", "transposed"])
@pytest.mark.parametrize("phase", ["above", "below"])
def test_classify_box_of_a_small_box_is_the_class_of_its_voxels(dtype, layout, phase):
    # A box whose trilinear cells span at most 512 voxel centres is classified by those voxels
    # alone: Inside or Outside exactly when all of them are on one side of the threshold (the
    # scan in the array's own type, row by row, and its stop once both sides are seen). The
    # transposed view has no unit stride along x.
    base = smooth_noise((30, 28, 26), seed=12, sigma=2.5).astype(dtype)
    a = base if layout == "contiguous" else base.transpose(2, 1, 0)
    thr = float(np.median(base)) + 0.5
    d = VoxelDomain(a, SPACING, ORIGIN, InsideRule("threshold", threshold=thr, phase=phase))
    if layout == "transposed":
        assert np.shares_memory(d.array, base)  # the view itself, not a copy
    ind = d.indicator()
    sp, org, n = np.array(SPACING), np.array(ORIGIN), np.array(a.shape[::-1])
    rng = np.random.default_rng(13)
    seen = {1: 0, 2: 0, 3: 0}
    for _ in range(1500):
        size = sp * rng.uniform(0.1, 4.5, 3)
        lo = org + rng.uniform(0, 1, 3) * (n * sp - size)
        hi = lo + size
        i0 = np.clip(np.floor((lo - org) / sp - 0.5), 0, n - 1).astype(int)
        i1 = np.clip(np.ceil((hi - org) / sp - 0.5), 0, n - 1).astype(int)
        if np.prod(i1 - i0 + 1) > 512:
            continue
        v = a[i0[2]:i1[2] + 1, i0[1]:i1[1] + 1, i0[0]:i1[0] + 1].astype(float)
        inside = v > thr if phase == "above" else v < thr
        if inside.all():
            want = _core.BOX_INSIDE
        elif not inside.any() and (v != thr).all():
            want = _core.BOX_OUTSIDE
        else:
            want = _core.BOX_MIXED
        got = ind.classify_box(tuple(lo), tuple(hi))
        assert got == want, (lo, hi, v.min(), v.max())
        seen[got] += 1
    assert min(seen.values()) > 100, seen


# --- with_box: the channel set-up pads with a fill of one phase ---------------------------

def test_with_box_pads_with_an_outside_fill():
    a = smooth_noise((10, 12, 14), seed=8)
    rule = InsideRule("threshold", threshold=100, phase="above")
    d = VoxelDomain(a, (1, 1, 1), (0, 0, 0), rule)
    big = d.with_box((-3, 0, 0), (17, 12, 10))
    assert big.box == ((-3.0, 0.0, 0.0), (17.0, 12.0, 10.0))
    assert big.array.shape == (10, 12, 20)
    assert big.info["padding_voxels"]["lo_xyz"] == [3, 0, 0]
    assert big.voxel_fraction() * 20 == pytest.approx(d.voxel_fraction() * 14)
    p = rows(centres(a.shape, (1, 1, 1), (0, 0, 0)))
    np.testing.assert_array_equal(big.indicator().values(p), d.indicator().values(p))
    assert np.all(big.indicator().values(rows([[-2.5, 5, 5], [16.5, 5, 5]])) > 0)
    # each rule has a fill outside the object
    for r in [InsideRule("threshold", threshold=100, phase="below"), InsideRule("interval", lo=50, hi=90),
              InsideRule("labels", labels=(0, 1)), InsideRule("level_set")]:
        dd = VoxelDomain(a.astype(np.float32) if r.kind == "level_set" else a, (1, 1, 1), (0, 0, 0), r)
        pad = dd.with_box((-2, 0, 0), (14, 12, 10))
        assert np.all(pad.indicator().values(rows([[-1.5, 6, 5]])) > 0), r
    b = VoxelDomain(a > 100).with_box((0, 0, -1), (14, 12, 10))
    assert b.source_dtype == np.bool_ and b.indicator().values(rows([[7, 6, -0.5]]))[0] > 0
    with pytest.raises(InputError) as e:  # nothing in uint8 is below a threshold of 0
        VoxelDomain(a, rule=InsideRule("threshold", threshold=0, phase="above")).with_box((-1, 0, 0), (14, 12, 10))
    assert e.value.field == "fill"


# --- bad input ---------------------------------------------------------------------------------

def test_nan_in_a_level_set_is_an_input_error():
    a = np.ones((8, 8, 8), np.float32)
    a[3, 4, 5] = np.nan
    with pytest.raises(InputError) as e:
        VoxelDomain(a, rule=InsideRule("level_set"))
    assert e.value.field == "array" and "NaN" in str(e.value)


def test_other_bad_volumes():
    with pytest.raises(InputError) as e:
        VoxelDomain(np.zeros((4, 4)), rule=InsideRule("level_set"))
    assert e.value.field == "array"
    with pytest.raises(InputError) as e:
        VoxelDomain(np.zeros((4, 4, 4), np.complex64), rule=InsideRule("level_set"))
    assert e.value.field == "array"
    with pytest.raises(InputError) as e:
        VoxelDomain(np.zeros((4, 4, 4), np.uint8))  # numeric data need a rule
    assert e.value.field == "threshold"
    with pytest.raises(InputError) as e:
        VoxelDomain(np.zeros((4, 4, 4), np.uint8), spacing=(1, 0, 1), rule=InsideRule("level_set"))
    assert e.value.field == "spacing"
    with pytest.raises(InputError) as e:
        VoxelDomain(np.zeros((4, 4, 4), np.uint8), rule=InsideRule("interval", lo=5, hi=1))
    assert e.value.field == "interval"
    with pytest.raises(InputError) as e:
        VoxelDomain(np.zeros((4, 4, 4), np.uint8), rule=InsideRule("threshold", threshold=3))
    assert e.value.field == "phase"


# --- a real scan ------------------------------------------------------------------------------

def test_real_berea_scan_pore_fraction_and_conservative_boxes(ct_dir):
    tifffile = pytest.importorskip("tifffile")
    a = tifffile.imread(ct_dir / "berea_128.tif")
    assert a.shape == (128, 128, 128) and a.dtype == np.uint8
    d = VoxelDomain(a, (1.0, 1.0, 1.0), (0, 0, 0), InsideRule("threshold", threshold=127, phase="below"))
    assert np.shares_memory(d.array, a)
    assert d.voxel_fraction() == pytest.approx(0.201, abs=0.001)  # the README's pore fraction
    ind = d.indicator()
    # the indicator at the voxel centres is the rule
    c = rows(centres(a.shape, (1, 1, 1), (0, 0, 0)))
    assert np.array_equal(ind.values(c) < 0, (a <= 127).ravel())
    # dense sampling of the trilinear indicator stays near the voxel fraction
    p = np.ascontiguousarray(np.random.default_rng(10).uniform(0, 128, size=(1_000_000, 3)))
    assert np.mean(ind.values(p) < 0) == pytest.approx(0.201, abs=0.01)
    # boxes of tet sizes: Inside/Outside only when every sample agrees
    rng = np.random.default_rng(11)
    u = np.linspace(0, 1, 5)
    grid = np.stack(np.meshgrid(u, u, u, indexing="ij"), -1).reshape(-1, 3)
    seen = {1: 0, 2: 0, 3: 0}
    for _ in range(800):
        size = rng.uniform(0.5, 8, 3)
        lo = rng.uniform(0, 128 - size)
        cls = ind.classify_box(tuple(lo), tuple(lo + size))
        seen[cls] += 1
        if cls != _core.BOX_MIXED:
            v = ind.values(rows(lo + np.concatenate([grid, rng.random((100, 3))]) * size))
            assert np.all(v < 0) if cls == _core.BOX_INSIDE else np.all(v > 0)
    assert seen[1] > 5 and seen[2] > 100 and seen[3] > 100, seen  # pores are thin: few inside
