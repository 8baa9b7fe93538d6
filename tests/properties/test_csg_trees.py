"""Generated CSG trees (``mesher.csg`` models): primitives placed at random in and around a box
of random proportions, combined by union, intersection, difference, complement and transforms,
meshed at the default sizes (and at h_min = h_max / 4) in both orientations and every ``material``. Every mesh keeps the
guarantees of ``guarantees.py``, with the CSG floor of the dihedral angle."""
from __future__ import annotations

import functools
import json

import pytest
import mesher
from mesher.api import resolve_options
from hypothesis import assume, example, given
from hypothesis import strategies as st

from mesher.domain import CsgDomain

from .guarantees import (DIHEDRAL_FLOOR_CSG, GROUPS, PROPERTY_SETTINGS, broken, measure,
                         sampled_inside_volume)

coord = st.floats(-0.2, 1.2)
point = st.tuples(coord, coord, coord)
radius = st.floats(0.08, 0.5)
unit = st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)).filter(
    lambda v: sum(x * x for x in v) > 0.05)


@st.composite
def box_prim(draw):
    a, b = draw(point), draw(point)
    lo = [min(x, y) for x, y in zip(a, b)]
    hi = [max(x, y) + 0.1 for x, y in zip(a, b)]
    return {"box": {"min": lo, "max": hi}}


@st.composite
def two_points(draw):
    p0 = draw(point)
    d = draw(unit)
    length = draw(st.floats(0.2, 1.0))
    n = sum(x * x for x in d) ** 0.5
    return p0, [p + length * x / n for p, x in zip(p0, d)]


@st.composite
def cylinder(draw):
    p0, p1 = draw(two_points())
    return {"cylinder": {"p0": list(p0), "p1": p1, "radius": draw(st.floats(0.08, 0.35))}}


@st.composite
def cone(draw):
    p0, p1 = draw(two_points())
    return {"cone": {"p0": list(p0), "p1": p1, "r0": draw(st.floats(0.0, 0.35)),
                     "r1": draw(st.floats(0.1, 0.35))}}


primitives = st.one_of(
    st.builds(lambda c, r: {"sphere": {"center": list(c), "radius": r}}, point, radius),
    box_prim(), cylinder(), cone(),
    st.builds(lambda c, a, R, r: {"torus": {"center": list(c), "axis": list(a), "major": R,
                                            "minor": min(r, 0.8 * R)}},
              point, unit, st.floats(0.15, 0.45), st.floats(0.06, 0.2)),
    st.builds(lambda c, r: {"ellipsoid": {"center": list(c), "radii": list(r)}},
              point, st.tuples(radius, radius, radius)),
    st.builds(lambda p, n: {"halfspace": {"point": list(p), "normal": list(n)}}, point, unit),
)


def combine(children):
    return st.one_of(
        st.lists(children, min_size=2, max_size=3).map(lambda c: {"union": c}),
        st.lists(children, min_size=2, max_size=3).map(lambda c: {"intersection": c}),
        st.lists(children, min_size=2, max_size=3).map(lambda c: {"difference": c}),
        children.map(lambda c: {"complement": c}),
        st.builds(lambda c, t, a, deg, s: {"transform": {
            "translate": list(t), "rotate": {"axis": list(a), "angle_deg": deg}, "scale": s,
            "shape": c}}, children, st.tuples(*[st.floats(-0.2, 0.2)] * 3), unit,
            st.floats(-180, 180), st.floats(0.7, 1.3)),
    )


trees = st.recursive(primitives, combine, max_leaves=5)


@st.composite
def csg_cases(draw):
    ext = [draw(st.floats(0.6, 1.4)) for _ in range(3)]
    return dict(box={"min": [0.0, 0.0, 0.0], "max": ext}, shape=draw(trees),
                orientation=draw(st.sampled_from(["aligned", "rotated"])),
                material=draw(st.sampled_from(["inside", "outside", "both"])),
                h_min_fraction=draw(st.sampled_from([None, 0.25])))


@functools.lru_cache(maxsize=None)
def _broken_of(case_json):
    """The broken guarantees of one case's mesh; None when the case has no interface to mesh."""
    case = json.loads(case_json)
    domain = CsgDomain({"box": case["box"], "shape": case["shape"]})
    opts = {"orientation": case["orientation"], "material": case["material"], "threads": 1}
    if case["h_min_fraction"]:
        opts["h_min"] = case["h_min_fraction"] * domain.default_sizes()[0]
    resolved = resolve_options(domain, opts)
    h = resolved.h_surface
    # an empty or full box has no interface to mesh: out of this test's scope
    v_in = sampled_inside_volume(domain.indicator(), domain.box, resolved.h_max / 4)
    v_box = 1.0
    for a, b in zip(*domain.box):
        v_box *= b - a
    if not 0.02 * v_box < v_in < 0.98 * v_box:
        return None
    mesh = mesher.generate(domain, opts)
    r = measure(mesh, domain.box, domain.indicator(), h, case["material"])
    return broken(r, DIHEDRAL_FLOOR_CSG, min_piece_volume=(h / 2) ** 3)


def check(case, group):
    bad = _broken_of(json.dumps(case, sort_keys=True))
    assume(bad is not None)
    bad = {k: v for k, v in bad.items() if k in GROUPS[group]}
    assert not bad, f"{case}: {bad}"


# Cases generated here that broke a guarantee on the mesher as first tested (what broke, by how
# much, in the comment); they are tried first on every run.
REGRESSIONS = [
    # material both, a turned union of a box, a cone and a sphere: 3 non-manifold vertices
    dict(box={"min": [0.0, 0.0, 0.0], "max": [0.8959032245899939, 0.6077801902694576, 0.7595922438440399]},
         shape={"transform": {
             "translate": [-1.877397493005692e-132, -0.17778241576714696, -0.025110862951050056],
             "rotate": {"axis": [2.0278981350195497e-189, 0.26161903243542306, 0.6155573635926723],
                        "angle_deg": 17.55469222925177},
             "scale": 1.1,
             "shape": {"union": [
                 {"box": {"min": [-1.4157080197173744e-44, -2.225073858507203e-309, 4.843792868021359e-256],
                          "max": [0.1, 0.36161903243542304, 0.7155573635926723]}},
                 {"cone": {"p0": [-0.034142287633762425, 0.3, -0.025639153799614012],
                           "p1": [-0.49861091160875637, 0.3, -0.3688999671472529],
                           "r0": 9.286028855171467e-90, "r1": 0.2401517034654211}},
                 {"sphere": {"center": [0.8015813223938548, -1.2097656128128108e-202, 1.0],
                             "radius": 0.49999999999999994}}]}}},
         orientation="aligned", material="both", h_min_fraction=0.25),
    # a union whose box lies on the domain's ymin face (5e-294 from it): smoothing moved 20
    # interface nodes to y < 0, by up to 5.1e-10
    dict(box={"min": [0.0, 0.0, 0.0], "max": [1.1945741298217873, 1.3871389783073171, 1.3543593763448039]},
         shape={"union": [
             {"ellipsoid": {"center": [0.2869354664797175, -0.1819958299388607, -0.07487384343084647],
                            "radii": [0.1298168628462101, 0.12798144844811687, 0.3299126421032273]}},
             {"ellipsoid": {"center": [2.2250738585e-313, -5.960464477539063e-08, 0.6815190445457933],
                            "radii": [0.3333333333333333, 0.12534712802432432, 0.13447678671603985]}},
             {"box": {"min": [0.19999999999999996, 5.5412712818692364e-294, 0.17435654153313468],
                      "max": [1.1356559870482825, 0.27665137401896644, 0.35936434719772514]}}]},
         orientation="aligned", material="inside", h_min_fraction=None),
    # material both, complement of a torus cut by the box: region 1's boundary not closed
    # (30 boundary edges not in exactly two of its triangles); min dihedral 7.7°
    dict(box={"min": [0.0, 0.0, 0.0], "max": [0.7155446471115369, 0.8923436282361337, 0.9495093752870845]},
         shape={"complement": {"torus": {"center": [0.3671246984311092, 0.0, 0.0],
                                         "axis": [0.3671246984311092, -0.4494369988814507, -0.3333333333333333],
                                         "major": 0.22146419290831543, "minor": 0.15458041687679475}}},
         orientation="rotated", material="both", h_min_fraction=None),
    # the same torus turned: region 1's boundary not closed (4 edges); min dihedral 1.96°
    dict(box={"min": [0.0, 0.0, 0.0], "max": [0.7155446471115369, 0.8923436282361337, 0.9495093752870845]},
         shape={"complement": {"torus": {"center": [0.3671246984311092, 0.0, 0.0],
                                         "axis": [0.3671246984311092, 0.0, 0.0],
                                         "major": 0.22146419290831543, "minor": 0.15458041687679475}}},
         orientation="aligned", material="both", h_min_fraction=None),
    # material outside, a union whose box lies on two of the domain's faces (5e-142, 3e-267
    # away) and a half-space: after smoothing a tet of 8e-15 next to a void of region 1 at the
    # x+ y+ z+ corner (the box itself is filled: material both gives its volume)
    dict(box={"min": [0.0, 0.0, 0.0], "max": [0.7482465431886253, 0.7702292514786169, 1.011009805012805]},
         shape={"complement": {"complement": {"union": [
             {"box": {"min": [-5.423284032668823e-142, 3.4076248973404667e-267, 0.3],
                      "max": [1.2000000000000002, 0.33270320568566925, 0.6]}},
             {"ellipsoid": {"center": [0.2067995301552919, -0.022765368469961106, 1e-06],
                            "radii": [0.4997692376451799, 0.3333333333333333, 0.37193696902953977]}},
             {"halfspace": {"point": [-0.0, 0.7157721599838229, 0.3962015658551004],
                            "normal": [0.9947588045699014, 0.023661206567242354, -0.8869277585339441]}}]}}},
         orientation="rotated", material="outside", h_min_fraction=0.25),
    # a box whose faces nearly coincide with the domain's (1e-9, 1e-4 away): min dihedral 0.16°
    dict(box={"min": [0.0, 0.0, 0.0], "max": [0.906178643179239, 0.7335578600244549, 0.9]},
         shape={"complement": {"complement": {"box": {
             "min": [0.0001019935314515318, 1e-09, 0.23215950778174543],
             "max": [1.005448938097984, 0.13968831332825152, 0.9761165282094352]}}}},
         orientation="rotated", material="both", h_min_fraction=None),
]


def with_regressions(f):
    for case in REGRESSIONS:
        f = example(case)(f)
    return f


HOLDING = ["box", "one_piece", "small_pieces", "volume"]
NOT_YET = {
    "manifold": "non-manifold vertices remain where two pieces of a region touch at a node",
    "valid": "a near-zero-volume tet next to a void at a box corner (material outside, a box "
             "primitive on two box faces)",
    "min_dihedral": "the 10° floor is not met where the surface meets the box at a small angle "
                    "or nearly coincides with a box face",
    "mean_q": "mean q is below 0.75 on meshes dominated by surface tets",
}


@pytest.mark.parametrize("group", HOLDING + list(NOT_YET))
def test_csg_tree_meshes_keep_the_guarantee(group, request):
    if group in NOT_YET:
        request.applymarker(pytest.mark.xfail(reason=NOT_YET[group], strict=True))

    @PROPERTY_SETTINGS
    @with_regressions
    @given(csg_cases())
    def run(case):
        check(case, group)

    run()


#: Found by the suite while the examples still depended on which tests had run before (the
#: pinned constant pool in conftest.py no longer draws it): a box primitive whose face lies
#: 5e-324 outside the box face y = 0 and an ellipsoid centred on z = 1, material outside; the
#: volume is off by 1.4 times the tolerance.
BOX_FACE_WITHIN_ROUNDING = dict(
    box={"min": [0.0, 0.0, 0.0], "max": [1.0048575632894683, 1.1, 1.0]},
    shape={"difference": [
        {"box": {"min": [0.423522751406366, -5e-324, -0.02630756264224593],
                 "max": [0.8324979272569154, 1.2999999999999998, 0.10000000000000023]}},
        {"ellipsoid": {"center": [0.8095368951532524, 0.19394705039430965, 1.0],
                       "radii": [0.14209187448136434, 0.38393376966093773, 0.15127796439504748]}},
        {"halfspace": {"point": [0.030454837434266108, 1.0994129100793828, 1.1800259149110635],
                       "normal": [0.10381297588230232, 1.1754943508222875e-38, -0.7373910250807958]}}]},
    orientation="aligned", material="outside", h_min_fraction=None)


@pytest.mark.xfail(strict=True, raises=AssertionError, reason="a primitive's face within rounding "
                   "of a box face is not snapped to it (a snap relative to the cell size is not built)")
def test_primitive_face_within_rounding_of_a_box_face_keeps_the_volume():
    bad = _broken_of(json.dumps(BOX_FACE_WITHIN_ROUNDING, sort_keys=True))
    assert bad is not None and "volume" not in bad, bad
