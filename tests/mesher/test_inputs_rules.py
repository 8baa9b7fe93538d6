"""Inside rules against analytic cases: the voxel fraction under each rule,
and the domain's indicator, agree with the exact volume of the shape the voxels sample."""
from __future__ import annotations

import math

import numpy as np
import pytest

from mesher.errors import InputError
from mesher.io import Volume, choose_rule, load_domain, rule_mask, volume_domain
from mesher.options import MeshOptions

N = 48
S = (0.5, 0.5, 0.5)


def radius_field(n=N, s=S, centre=None):
    """Distance of each voxel centre from the volume's centre, physical units."""
    c = centre if centre is not None else (n * s[0] / 2, n * s[1] / 2, n * s[2] / 2)
    z, y, x = np.meshgrid(*[(np.arange(n) + 0.5) * s[i] - c[i] for i in (2, 1, 0)],
                          indexing="ij")
    return np.sqrt(x * x + y * y + z * z)


def voxel_volume(mask, s=S):
    return float(np.count_nonzero(mask)) * s[0] * s[1] * s[2]


def test_level_set_of_a_sphere():
    r = 7.3
    phi = (radius_field() - r).astype(np.float32)
    dom = volume_domain(Volume(phi, S, (0, 0, 0)), {"level_set": True})
    assert dom.rule.kind == "level_set"
    exact = 4 / 3 * math.pi * r ** 3
    assert voxel_volume(dom.inside_voxels()) == pytest.approx(exact, rel=0.01)
    # the indicator is negative inside, positive outside, zero on the sphere
    ind = dom.indicator()
    c = N * S[0] / 2
    pts = np.array([[c, c, c], [c + r + 1, c, c], [c, c + r - 1, c]], dtype=float)
    v = np.asarray(ind.values(pts))
    assert v[0] < 0 and v[1] > 0 and v[2] < 0


def test_interval_volume_is_a_spherical_shell():
    lo, hi = 4.0, 9.0
    rf = radius_field()
    dom = volume_domain(Volume(rf, S, (0, 0, 0)), {"interval": (lo, hi)})
    exact = 4 / 3 * math.pi * (hi ** 3 - lo ** 3)
    assert voxel_volume(dom.inside_voxels()) == pytest.approx(exact, rel=0.01)
    assert dom.info["voxel_fraction"] == pytest.approx(exact / (N * S[0]) ** 3, rel=0.01)


def test_labels_select_voxels_exactly():
    a = np.zeros((20, 16, 12), np.int16)
    a[2:12, 3:11, 1:7] = 1      # 10 x 8 x 6 = 480 voxels
    a[13:18, 1:6, 6:11] = 3     # 125 voxels
    a[5:9, 12:15, 8:11] = 2     # 36 voxels, not selected
    s = (0.2, 0.3, 0.4)
    dom = volume_domain(Volume(a, s, (0, 0, 0)), {"labels": [1, 3]})
    assert dom.rule.kind == "labels"
    assert np.count_nonzero(dom.inside_voxels()) == 605
    assert voxel_volume(dom.inside_voxels(), s) == pytest.approx(605 * 0.2 * 0.3 * 0.4)
    with pytest.raises(InputError) as e:
        volume_domain(Volume(a.astype(np.float32), s, (0, 0, 0)), {"labels": [1]})
    assert e.value.field == "labels"


def test_boolean_is_inside_where_true_numeric_needs_a_rule():
    b = radius_field() <= 6.0
    dom = volume_domain(Volume(b, S, (0, 0, 0)))
    assert dom.rule.kind == "bool"
    assert np.count_nonzero(dom.inside_voxels()) == np.count_nonzero(b)
    with pytest.raises(InputError) as e:
        volume_domain(Volume(b.astype(np.uint8), S, (0, 0, 0)))
    assert e.value.field == "threshold"
    with pytest.raises(InputError) as e:
        volume_domain(Volume(b, S, (0, 0, 0)), {"threshold": 0.5, "phase": "above"})
    assert e.value.field == "threshold"


@pytest.mark.parametrize("phase,t,eff", [("below", 127, 127.5), ("above", 127, 126.5),
                                          ("below", 99.2, 99.5), ("above", 99.2, 99.5)])
def test_integer_threshold_moves_to_the_half_integer(phase, t, eff):
    a = np.arange(256, dtype=np.uint8).reshape(4, 8, 8)
    o = MeshOptions(threshold=t, phase=phase)
    rule = choose_rule(a, o)
    assert rule["threshold"] == eff
    ref = a <= t if phase == "below" else a >= t
    np.testing.assert_array_equal(rule_mask(a, rule), ref)  # same voxels as the user's rule


def test_float_threshold_is_kept():
    a = np.linspace(0, 1, 64, dtype=np.float32).reshape(4, 4, 4)
    rule = choose_rule(a, MeshOptions(threshold=0.25, phase="above"))
    assert rule["threshold"] == 0.25


def test_otsu_separates_two_grey_levels():
    rng = np.random.default_rng(3)
    ball = radius_field() <= 8.0
    grey = np.where(ball, 60, 180) + rng.normal(0, 12, ball.shape)
    grey = np.clip(grey, 0, 255).astype(np.uint8)
    info = {}
    rule = choose_rule(grey, MeshOptions(threshold="otsu", phase="below"), info)
    assert 90 < info["threshold_otsu"] < 150
    m = rule_mask(grey, rule)
    assert np.count_nonzero(m != ball) < 0.001 * m.size
    dom = volume_domain(Volume(grey, S, (0, 0, 0)), {"threshold": "otsu", "phase": "below"})
    assert dom.rule.threshold == rule["threshold"]
    assert dom.info["threshold_otsu"] == info["threshold_otsu"]


def test_load_domain_from_a_file(tmp_path):
    phi = (radius_field() - 6.0).astype(np.float32)
    np.save(tmp_path / "sdf.npy", phi)
    dom = load_domain(tmp_path / "sdf.npy", {"level_set": True, "spacing": S})
    assert dom.box == ((0, 0, 0), (N * S[0],) * 3)
    assert dom.info["source"] == "sdf.npy" and dom.info["format"] == "npy"
    assert dom.info["voxel_fraction"] == pytest.approx(4 / 3 * math.pi * 216 / (N * S[0]) ** 3,
                                                       rel=0.01)


GREY_RULES = [{"threshold": "otsu", "phase": "above"}, {"threshold": "otsu", "phase": "below"},
              {"threshold": 120, "phase": "above"}, {"threshold": 120.25, "phase": "below"},
              {"interval": (80, 160.5)}]


@pytest.mark.parametrize("dtype, options", [(d, o) for d in (np.uint8, np.float32) for o in GREY_RULES]
                         + [(np.uint8, {"labels": [60, 180, 60]})])
def test_files_and_domains_resolve_a_rule_alike(dtype, options):
    """One resolver (mesher.domain.resolve_inside_rule): the readers' choose_rule and a
    VoxelDomain given the same rule end with the same rule and the same inside voxels."""
    from mesher.domain import InsideRule, VoxelDomain

    rng = np.random.default_rng(5)
    grey = np.where(radius_field() <= 8.0, 60, 180)
    if "labels" not in options:
        grey = np.clip(grey + rng.normal(0, 20, grey.shape).round(), 0, 255)
    a = grey.astype(dtype)
    o = MeshOptions(**options)
    info = {}
    rule = choose_rule(a, o, info)
    dom = VoxelDomain(a, S, rule=InsideRule.from_options(o))
    assert dom.rule.describe() == InsideRule(**rule).describe()
    assert np.array_equal(dom.inside_voxels(), rule_mask(a, rule))
    if options.get("threshold") == "otsu":
        assert dom.info["threshold_otsu"] == info["threshold_otsu"]


@pytest.mark.parametrize("dtype", [np.uint8, np.float32])
def test_otsu_phases_are_his_two_classes(dtype):
    """below is v <= t, above is v > t: every voxel is in exactly one, the ones at t below."""
    rng = np.random.default_rng(6)
    grey = np.clip(np.where(radius_field() <= 8.0, 60, 180) + rng.normal(0, 20, (N, N, N)).round(),
                   0, 255).astype(dtype)
    info = {}
    above = rule_mask(grey, choose_rule(grey, MeshOptions(threshold="otsu", phase="above"), info))
    below = rule_mask(grey, choose_rule(grey, MeshOptions(threshold="otsu", phase="below")))
    t = info["threshold_otsu"]
    if dtype == np.uint8:  # integer data: Otsu's t is a grey value, the tie this is about
        assert np.count_nonzero(grey == t) > 0
    assert np.array_equal(above, ~below)
    assert np.array_equal(below, grey <= t)
