"""CSG indicator: values against analytic signed distances, volumes of every primitive and
operation against exact formulas (dense sampling of the C++ indicator), conservative box
classification, and the validation of bad specs."""
from __future__ import annotations

import math

import numpy as np
import pytest

from mesher import InputError, _core
from mesher.csg import MAX_DEPTH, compile_spec, parse_spec
from mesher.domain import CsgDomain

RNG = np.random.default_rng(20121)


def dom(shape, lo=(-2, -2, -2), hi=(2, 2, 2)):
    return CsgDomain({"box": {"min": list(lo), "max": list(hi)}, "shape": shape})


def grid_points(lo, hi, n):
    """Cell centres of an n^3 grid over [lo, hi] (midpoint rule)."""
    axes = [lo[a] + (np.arange(n) + 0.5) * (hi[a] - lo[a]) / n for a in range(3)]
    z, y, x = np.meshgrid(axes[2], axes[1], axes[0], indexing="ij")
    return np.ascontiguousarray(np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1))


def sampled_volume(d: CsgDomain, n: int = 160) -> float:
    lo, hi = d.box
    v = d.indicator().values(grid_points(lo, hi, n))
    return float(np.count_nonzero(v < 0)) / v.size * float(np.prod(np.subtract(hi, lo)))


def random_points(n, lo=-2.0, hi=2.0):
    return np.ascontiguousarray(RNG.uniform(lo, hi, size=(n, 3)))


# --- values against analytic signed distances ------------------------------------------------

def test_sphere_and_box_are_exact_signed_distances():
    p = random_points(20000)
    v = dom({"sphere": {"center": [0.1, -0.2, 0.3], "radius": 0.7}}).indicator().values(p)
    np.testing.assert_allclose(v, np.linalg.norm(p - [0.1, -0.2, 0.3], axis=1) - 0.7, atol=1e-12)

    lo, hi = np.array([-0.5, -0.25, 0.0]), np.array([0.5, 0.75, 1.5])
    v = dom({"box": {"min": lo.tolist(), "max": hi.tolist()}}).indicator().values(p)
    c, h = (lo + hi) / 2, (hi - lo) / 2
    q = np.abs(p - c) - h
    exact = np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0)
    np.testing.assert_allclose(v, exact, atol=1e-12)


def _meridian(p, p0, p1):
    ax = np.subtract(p1, p0) / np.linalg.norm(np.subtract(p1, p0))
    d = p - p0
    z = d @ ax
    rho = np.linalg.norm(d - np.outer(z, ax), axis=1)
    return rho, z, float(np.linalg.norm(np.subtract(p1, p0)))


def _polygon_sd(rho, z, poly):
    """Signed distance, in the meridian half plane, to the solid of revolution of a convex
    polygon (counter-clockwise) whose last edge lies on the axis: distance to every edge but
    the axis, inside when left of all edges."""
    d = np.full(rho.shape, np.inf)
    inside = np.ones(rho.shape, bool)
    for i in range(len(poly)):
        a, b = np.asarray(poly[i]), np.asarray(poly[(i + 1) % len(poly)])
        e = b - a
        w = np.stack([rho - a[0], z - a[1]], axis=1)
        t = np.clip(w @ e / (e @ e), 0, 1)
        if i < len(poly) - 1:
            d = np.minimum(d, np.linalg.norm(w - np.outer(t, e), axis=1))
        inside &= (e[0] * w[:, 1] - e[1] * w[:, 0]) >= 0
    return np.where(inside, -d, d)


def test_cylinder_cone_torus_halfspace_are_exact_signed_distances():
    p = random_points(20000)
    p0, p1 = np.array([-0.3, 0.2, -0.8]), np.array([0.6, -0.1, 0.9])
    rho, z, L = _meridian(p, p0, p1)

    v = dom({"cylinder": {"p0": p0.tolist(), "p1": p1.tolist(), "radius": 0.4}}).indicator().values(p)
    np.testing.assert_allclose(v, _polygon_sd(rho, z, [(0, 0), (0.4, 0), (0.4, L), (0, L)]), atol=1e-9)

    v = dom({"cone": {"p0": p0.tolist(), "p1": p1.tolist(), "r0": 0.7, "r1": 0.2}}).indicator().values(p)
    np.testing.assert_allclose(v, _polygon_sd(rho, z, [(0, 0), (0.7, 0), (0.2, L), (0, L)]), atol=1e-9)

    axis = np.array([1.0, 2.0, 2.0]) / 3.0
    v = dom({"torus": {"center": [0.1, 0.0, -0.1], "axis": [1, 2, 2], "major": 1.0, "minor": 0.3}}
            ).indicator().values(p)
    d = p - [0.1, 0.0, -0.1]
    zz = d @ axis
    rr = np.linalg.norm(d - np.outer(zz, axis), axis=1)
    np.testing.assert_allclose(v, np.hypot(rr - 1.0, zz) - 0.3, atol=1e-12)

    v = dom({"halfspace": {"point": [0, 0, 0.5], "normal": [0, 0, 2]}}).indicator().values(p)
    np.testing.assert_allclose(v, p[:, 2] - 0.5, atol=1e-12)


def test_ellipsoid_is_a_sign_correct_lipschitz_bound():
    c, r = np.array([0.1, 0.2, -0.1]), np.array([1.2, 0.5, 0.8])
    ind = dom({"ellipsoid": {"center": c.tolist(), "radii": r.tolist()}}).indicator()
    p = random_points(20000)
    v = ind.values(p)
    np.testing.assert_array_equal(v < 0, (((p - c) / r) ** 2).sum(axis=1) < 1)
    # |v| never exceeds the distance to the surface (sampled densely: an upper bound of it)
    u, w = np.meshgrid(np.linspace(0, np.pi, 120), np.linspace(0, 2 * np.pi, 240))
    surf = c + r * np.stack([np.sin(u) * np.cos(w), np.sin(u) * np.sin(w), np.cos(u)], -1).reshape(-1, 3)
    sub = p[:200]
    dist = np.sqrt(((sub[:, None, :] - surf[None, :, :]) ** 2).sum(-1)).min(axis=1)
    assert np.all(np.abs(v[:200]) <= dist + 1e-9)


def test_operations_stay_lipschitz_1():
    shape = {"difference": [
        {"union": [{"box": {"min": [-1, -1, -1], "max": [1, 0.5, 1]}},
                   {"torus": {"center": [0, 0, 0], "axis": [0, 1, 0], "major": 1.2, "minor": 0.2}}]},
        {"transform": {"translate": [0.2, 0, 0], "rotate": {"axis": [1, 1, 0], "angle_deg": 30},
                       "scale": [0.5, 1.5, 1.0], "shape": {"sphere": {"center": [0, 0, 0], "radius": 0.6}}}},
        {"complement": {"halfspace": {"point": [0, 0, -0.9], "normal": [0, 0, -1]}}}]}
    ind = dom(shape).indicator()
    p = random_points(20000)
    q = p + RNG.normal(scale=0.05, size=p.shape)
    dv = np.abs(ind.values(p) - ind.values(np.ascontiguousarray(q)))
    assert np.all(dv <= np.linalg.norm(p - q, axis=1) + 1e-12)


def test_transform_maps_the_shape_forward():
    # a 2 x 1 x 1 box turned 90 degrees about z, then moved: occupies [-0.5, 0.5] x [-1, 1] + t
    box = {"box": {"min": [-1, -0.5, -0.5], "max": [1, 0.5, 0.5]}}
    t = {"transform": {"translate": [1, 2, 3], "rotate": {"axis": [0, 0, 1], "angle_deg": 90}, "shape": box}}
    ind = dom(t, lo=(-5, -5, -5), hi=(5, 5, 5)).indicator()
    inside = np.array([[1.4, 2.9, 3.4], [0.6, 1.1, 2.6]])
    outside = np.array([[1.6, 2.0, 3.0], [1.0, 3.1, 3.0], [2.5, 2.0, 3.0]])
    assert np.all(ind.values(inside) < 0) and np.all(ind.values(outside) > 0)
    # a uniform scale of a sphere is the sphere of the scaled radius, exactly
    s = {"transform": {"scale": 2.5, "translate": [0.3, 0, 0],
                       "shape": {"sphere": {"center": [0.1, 0, 0], "radius": 0.4}}}}
    p = random_points(5000)
    v = dom(s).indicator().values(p)
    np.testing.assert_allclose(v, np.linalg.norm(p - [0.55, 0, 0], axis=1) - 1.0, atol=1e-12)


def test_sphere_pack_is_the_exact_union():
    n = 3000
    c = RNG.uniform(-1, 1, size=(n, 3))
    r = RNG.uniform(0.01, 0.08, size=n)
    ind = dom({"spheres": {"centers": c.tolist(), "radii": r.tolist()}}).indicator()
    p = random_points(4000, -1.3, 1.3)
    exact = (np.sqrt(((p[:, None, :] - c[None]) ** 2).sum(-1)) - r).min(axis=1)
    v = ind.values(p)
    np.testing.assert_array_equal(v < 0, exact < 0)
    near = np.abs(exact) < 0.15  # exact within a few rings of cells
    np.testing.assert_allclose(v[near], exact[near], atol=1e-12)
    assert np.all(np.abs(v) <= np.abs(exact) + 1e-12)  # elsewhere a lower bound, same sign
    # a pack with one radius for all
    one = dom({"spheres": {"centers": c[:10].tolist(), "radii": 0.05}}).indicator().values(p)
    ex1 = (np.sqrt(((p[:, None, :] - c[None, :10]) ** 2).sum(-1)) - 0.05).min(axis=1)
    np.testing.assert_array_equal(one < 0, ex1 < 0)


def test_packed_bed_values_are_exact_everywhere_in_the_pack():
    rng = np.random.default_rng(31)
    c = disjoint_pack(8000, 0.024, seed=3)
    r = rng.uniform(0.02, 0.024, size=len(c))
    ind = CsgDomain({"box": {"min": [0, 0, 0], "max": [1, 1, 1]},
                     "shape": {"spheres": {"centers": c, "radii": r}}}).indicator()
    p = np.ascontiguousarray(rng.uniform(0.05, 0.95, size=(1500, 3)))
    exact = np.full(len(p), np.inf)
    for i in range(0, len(c), 1000):
        d = np.sqrt(((p[:, None, :] - c[None, i:i + 1000]) ** 2).sum(-1)) - r[i:i + 1000]
        exact = np.minimum(exact, d.min(axis=1))
    np.testing.assert_allclose(ind.values(p), exact, atol=1e-12)


# --- volumes against exact formulas (dense sampling in C++) ----------------------------------

def _tight(shape, lo, hi):
    return dom(shape, lo=lo, hi=hi)


VOLUME_CASES = [
    ("cylinder", {"cylinder": {"p0": [-0.6, -0.3, -0.5], "p1": [0.6, 0.3, 0.5], "radius": 0.35}},
     math.pi * 0.35 ** 2 * math.sqrt(1.2 ** 2 + 0.6 ** 2 + 1.0 ** 2)),
    ("cone_frustum", {"cone": {"p0": [0, 0, -0.7], "p1": [0, 0, 0.7], "r0": 0.8, "r1": 0.3}},
     math.pi * 1.4 / 3 * (0.8 ** 2 + 0.8 * 0.3 + 0.3 ** 2)),
    ("cone_tip", {"cone": {"p0": [0, -0.7, 0], "p1": [0, 0.7, 0], "r0": 0.0, "r1": 0.9}},
     math.pi * 1.4 / 3 * 0.9 ** 2),
    ("torus", {"torus": {"center": [0, 0, 0], "axis": [0, 1, 1], "major": 1.0, "minor": 0.35}},
     2 * math.pi ** 2 * 1.0 * 0.35 ** 2),
    ("ellipsoid", {"ellipsoid": {"center": [0.02, 0, 0], "radii": [0.95, 0.6, 0.4]}},
     4 / 3 * math.pi * 0.95 * 0.6 * 0.4),
    ("rotated_scaled_ellipsoid",
     {"transform": {"rotate": {"axis": [1, 1, 1], "angle_deg": 37}, "scale": [1.5, 0.8, 1.2],
                    "translate": [0.1, -0.1, 0.05],
                    "shape": {"ellipsoid": {"center": [0, 0, 0], "radii": [0.7, 0.6, 0.5]}}}},
     4 / 3 * math.pi * (0.7 * 1.5) * (0.6 * 0.8) * (0.5 * 1.2)),
    ("complement_in_box", {"complement": {"sphere": {"center": [0, 0, 0], "radius": 0.8}}},
     8.0 - 4 / 3 * math.pi * 0.8 ** 3),
    ("difference", {"difference": [{"box": {"min": [-0.9, -0.9, -0.9], "max": [0.9, 0.9, 0.9]}},
                                   {"sphere": {"center": [0, 0, 0], "radius": 0.6}},
                                   {"halfspace": {"point": [0, 0, 0.5], "normal": [0, 0, -1]}}]},
     # the sphere's cap above z = 0.5 (height 0.1) is cut off with the half space already
     1.8 ** 2 * 1.4 - (4 / 3 * math.pi * 0.6 ** 3 - math.pi * 0.1 ** 2 * (3 * 0.6 - 0.1) / 3)),
    # two spheres r = 0.6 at distance 0.6: the lens of intersection, and the union
    ("intersection", {"intersection": [{"sphere": {"center": [-0.3, 0, 0], "radius": 0.6}},
                                       {"sphere": {"center": [0.3, 0, 0], "radius": 0.6}}]},
     math.pi * (4 * 0.6 + 0.6) * (2 * 0.6 - 0.6) ** 2 / 12),
    ("union", {"union": [{"sphere": {"center": [-0.3, 0, 0], "radius": 0.6}},
                         {"sphere": {"center": [0.3, 0, 0], "radius": 0.6}}]},
     2 * 4 / 3 * math.pi * 0.6 ** 3 - math.pi * (4 * 0.6 + 0.6) * (2 * 0.6 - 0.6) ** 2 / 12),
]


@pytest.mark.parametrize("name,shape,exact", VOLUME_CASES, ids=[c[0] for c in VOLUME_CASES])
def test_volume_by_dense_sampling_within_1_percent(name, shape, exact):
    d = _tight(shape, (-1.0, -1.0, -1.0), (1.0, 1.0, 1.0))
    if name in ("torus", "rotated_scaled_ellipsoid"):
        d = _tight(shape, (-1.5, -1.5, -1.5), (1.5, 1.5, 1.5))
    vol = sampled_volume(d, 120)  # planes at +-0.5, 0.7, 0.9 fall on cell faces
    assert vol == pytest.approx(exact, rel=0.01)


def disjoint_pack(n, radius, lo=0.0, hi=1.0, seed=5):
    """n disjoint spheres of one radius: jittered centres of a cubic grid."""
    m = int(math.ceil(n ** (1 / 3)))
    cell = (hi - lo) / m
    assert 2 * radius < cell
    idx = np.stack(np.meshgrid(*[np.arange(m)] * 3, indexing="ij"), -1).reshape(-1, 3)[:n]
    rng = np.random.default_rng(seed)
    jitter = rng.uniform(-1, 1, size=(n, 3)) * (cell / 2 - radius) * 0.95
    return lo + (idx + 0.5) * cell + jitter


def test_pack_of_10000_disjoint_spheres_volume_within_1_percent():
    r = 0.018
    c = disjoint_pack(10_000, r)
    d = CsgDomain({"box": {"min": [0, 0, 0], "max": [1, 1, 1]},
                   "shape": {"spheres": {"centers": c, "radii": r}}})
    p = np.ascontiguousarray(np.random.default_rng(9).random((3_000_000, 3)))
    frac = np.count_nonzero(d.indicator().values(p) < 0) / len(p)
    assert frac == pytest.approx(10_000 * 4 / 3 * math.pi * r ** 3, rel=0.01)
    assert d.info["csg_pack_spheres"] == 10_000


# --- classify_box is conservative ------------------------------------------------------------

def test_classify_box_never_misses_the_surface():
    rng = np.random.default_rng(77)
    d = dom({"difference": [{"torus": {"center": [0, 0, 0], "axis": [0, 0, 1], "major": 1.0, "minor": 0.4}},
                            {"spheres": {"centers": rng.uniform(-1.2, 1.2, (200, 3)).tolist(), "radii": 0.1}}]})
    ind = d.indicator()
    counts = {1: 0, 2: 0, 3: 0}
    u = np.linspace(0, 1, 5)
    corners = np.stack(np.meshgrid(u, u, u, indexing="ij"), -1).reshape(-1, 3)
    for _ in range(3000):
        lo = rng.uniform(-1.8, 1.5, 3)
        hi = lo + rng.uniform(0.01, 0.3, 3)
        c = ind.classify_box(tuple(lo), tuple(hi))
        counts[c] += 1
        if c == _core.BOX_MIXED:
            continue
        v = ind.values(np.ascontiguousarray(lo + corners * (hi - lo)))
        if c == _core.BOX_INSIDE:
            assert np.all(v < 0)
        else:
            assert c == _core.BOX_OUTSIDE and np.all(v > 0)
    assert min(counts.values()) > 30  # all three answers occur


# --- the domain --------------------------------------------------------------------------------

def test_domain_box_sizes_and_with_box():
    d = dom({"sphere": {"center": [0, 0, 0], "radius": 0.5}}, lo=(-1, -1, -2), hi=(1, 1, 2))
    assert d.box == ((-1.0, -1.0, -2.0), (1.0, 1.0, 2.0))
    assert d.voxel_size is None
    assert d.default_sizes() == (0.5, 0.0625)
    assert d.indicator() is d.indicator()
    assert d.indicator().voxel_size == 0.0
    big = d.with_box((-3, -1, -2), (3, 1, 2))
    assert big.box == ((-3.0, -1.0, -2.0), (3.0, 1.0, 2.0))
    p = random_points(100)
    np.testing.assert_array_equal(big.indicator().values(p), d.indicator().values(p))
    with pytest.raises(InputError) as e:
        d.with_box((0, 0, 0), (1, 0, 1))
    assert e.value.field == "box"


def test_the_design_example_compiles_to_a_flat_program():
    spec = {"box": {"min": [0, 0, 0], "max": [1, 1, 1]},
            "shape": {"difference": [{"box": {"min": [0.1, 0.1, 0.1], "max": [0.9, 0.9, 0.9]}},
                                     {"sphere": {"center": [0.5, 0.5, 0.5], "radius": 0.3}}]}}
    prog = compile_spec(spec)
    assert prog.ops[:, 0].tolist() == [2, 1, 22]  # box, sphere, max(a, -b)
    assert prog.params.tolist() == [0.1, 0.1, 0.1, 0.9, 0.9, 0.9, 0.5, 0.5, 0.5, 0.3]
    vol = sampled_volume(CsgDomain(spec), 160)  # box faces on cell faces
    assert vol == pytest.approx(0.8 ** 3 - 4 / 3 * math.pi * 0.3 ** 3, rel=0.01)


# --- bad input: one typed error each, naming the field -----------------------------------------

BOX = {"min": [0, 0, 0], "max": [1, 1, 1]}


def test_unknown_node_names_its_path():
    with pytest.raises(InputError) as e:
        parse_spec({"box": BOX, "shape": {"union": [{"sphere": {"center": [0, 0, 0], "radius": 1}},
                                                    {"blob": {"size": 1}}]}})
    assert e.value.field == "shape.union[1]"
    assert "unknown CSG node" in str(e.value) and "blob" in str(e.value)


def test_negative_radius_names_its_path():
    with pytest.raises(InputError) as e:
        CsgDomain({"box": BOX, "shape": {"difference": [
            {"box": {"min": [0.1, 0.1, 0.1], "max": [0.9, 0.9, 0.9]}},
            {"sphere": {"center": [0.5, 0.5, 0.5], "radius": -0.3}}]}})
    assert e.value.field == "shape.difference[1].sphere.radius"
    assert str(e.value) == "shape.difference[1].sphere.radius: must be > 0"


def test_empty_box_is_refused():
    with pytest.raises(InputError) as e:
        parse_spec({"box": {"min": [0, 0, 0], "max": [1, 0, 1]},
                    "shape": {"sphere": {"center": [0, 0, 0], "radius": 1}}})
    assert e.value.field == "box"
    assert "empty or inverted box" in str(e.value)
    with pytest.raises(InputError) as e:  # an inverted primitive box too, with its path
        parse_spec({"box": BOX, "shape": {"complement": {"box": {"min": [0, 0, 0], "max": [-1, 1, 1]}}}})
    assert e.value.field == "shape.complement.box"


def test_too_deep_a_tree_is_refused():
    node = {"sphere": {"center": [0, 0, 0], "radius": 1}}
    for _ in range(MAX_DEPTH):
        node = {"complement": node}
    with pytest.raises(InputError) as e:
        parse_spec({"box": BOX, "shape": node})
    assert "deeper than" in str(e.value)
    assert e.value.field.startswith("shape.complement.complement")


def test_other_bad_specs():
    cases = [
        ({"box": BOX}, "shape"),
        ({"box": BOX, "shape": {"sphere": {"center": [0, 0], "radius": 1}}}, "shape.sphere.center"),
        ({"box": BOX, "shape": {"cylinder": {"p0": [0, 0, 0], "p1": [0, 0, 0], "radius": 1}}}, "shape.cylinder"),
        ({"box": BOX, "shape": {"union": []}}, "shape.union"),
        ({"box": BOX, "shape": {"spheres": {"centers": [[0, 0, 0]], "radii": [-1]}}}, "shape.spheres.radii"),
        ({"box": BOX, "shape": {"sphere": {"center": [0, 0, 0], "radius": 1, "colour": 3}}},
         "shape.sphere.colour"),
        ({"box": BOX, "shape": {"sphere": {"center": [0, float("nan"), 0], "radius": 1}}},
         "shape.sphere.center[1]"),
        ({"box": BOX, "shape": {"transform": {"scale": 0, "shape": {"sphere": {"center": [0, 0, 0], "radius": 1}}}}},
         "shape.transform.scale"),
    ]
    for spec, field in cases:
        with pytest.raises(InputError) as e:
            parse_spec(spec)
        assert e.value.field is not None and e.value.field.startswith(field), (spec, e.value.field)
    with pytest.raises(InputError):
        parse_spec("{not json")
