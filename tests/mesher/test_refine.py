"""Red-green refinement (paper §3.2, Fig. 5, Table II) and sizing (§3.2.1): the template mesh is
conforming, obeys the 2:1 rule, has only the q values of BCC tets and their green children, and
its element sizes follow h(d) = h_surface + grading * d."""
import numpy as np
import pytest

from mesher import _core, _core_testing
from mesher.sizing import resolve_sizes
from test_refine_checks import (Q_BCC, Q_GREEN, Q_TEMPLATE, check_conforming, diameters,
                                edge_diameter_ratio, edge_level_spread, quality, volume_in_box,
                                volumes)

C = [0.5, 0.5, 0.5]


def sphere_mesh(orientation="aligned", r=0.3, **opts):
    o = dict(h_max=0.25, h_min=0.25 / 8, grading=1.0, orientation=orientation)
    o.update(opts)
    return _core_testing.build_template(_core_testing.SphereIndicator(C, r), [0, 0, 0], [1, 1, 1], o)


@pytest.fixture(scope="module", params=["aligned", "rotated"])
def graded(request):
    return sphere_mesh(request.param, h_min=1 / 16)


def test_graded_mesh_has_only_bcc_and_green_qualities(graded):
    """Table II: every tet is a BCC tet (0.9) or a green child: (a) 0.4738 / 0.4912,
    (d) 0.3235 / 0.5084 / 0.5132 (no smoothing in the template)."""
    q = quality(graded["points"], graded["tets"])
    nearest = np.array(Q_TEMPLATE)[np.argmin(np.abs(q[:, None] - np.array(Q_TEMPLATE)), axis=1)]
    np.testing.assert_allclose(q, nearest, atol=5e-5)
    values, counts = np.unique(np.round(q, 4), return_counts=True)
    assert set(values) == set(Q_TEMPLATE)  # every class occurs
    # (d) makes 0.5084 twice as often as 0.3235 and 0.5132 (Table II: 1/2, 1/4, 1/4)
    c = dict(zip(values, counts))
    assert c[0.5084] == 2 * c[0.3235] == 2 * c[0.5132]
    assert c[0.3235] == graded["info"]["n_green_d"]
    assert c[0.4738] + c[0.4912] == 2 * graded["info"]["n_green_a"]
    # the paper's rounded values
    for v in (0.474, 0.491, 0.324, 0.508, 0.513):
        assert np.any(np.abs(q - v) < 6e-4)


def test_graded_mesh_is_conforming(graded):
    P, T = graded["points"], graded["tets"]
    assert volumes(P, T).min() > 0  # positively oriented
    check_conforming(P, T)


def test_two_to_one_rule(graded):
    """Tets sharing an edge (or a face) differ by at most one level, i.e. a factor 2 in size."""
    P, T, L = graded["points"], graded["tets"], graded["tet_level"]
    assert L.max() - L.min() == 2
    assert edge_level_spread(T, L, len(P)) <= 1
    # Green children are smaller than their parents, never by more than 1/0.83.
    assert edge_diameter_ratio(P, T) <= 2.0 / 0.829


def test_steep_grading_is_graded_by_the_rules_the_same_on_any_threads():
    """A small sphere with a steep size function: the sizing alone would put level-6 tets beside
    much coarser ones, so the 2:1 and closability sweeps do a large share of the refinement (each
    sweep judged on all threads, then applied in order). The result obeys the 2:1 rule, conforms,
    and is the same template on 1, 2 and 3 threads."""
    ms = [sphere_mesh("aligned", r=0.05, h_max=0.5, h_min=1 / 128, grading=8.0, threads=t) for t in (1, 2, 3)]
    m = ms[0]
    P, T, L = m["points"], m["tets"], m["tet_level"]
    assert L.max() - L.min() == 6
    assert m["info"]["n_refined_rules"] > 0.1 * m["info"]["n_refined_toobig"]
    assert m["info"]["n_rule_sweeps"] > 6
    assert edge_level_spread(T, L, len(P)) <= 1
    assert volumes(P, T).min() > 0
    check_conforming(P, T)
    for other in ms[1:]:
        np.testing.assert_array_equal(other["points"], P)
        np.testing.assert_array_equal(other["tets"], T)


def test_node_values_are_the_indicator():
    ind = _core_testing.SphereIndicator(C, 0.3)
    m = _core_testing.build_template(ind, [0, 0, 0], [1, 1, 1], dict(h_max=0.25, h_min=1 / 32))
    np.testing.assert_array_equal(m["node_value"], ind.values(m["points"]))


def test_surface_tets_reach_h_surface_and_size_grows_with_distance():
    r, hs = 0.3, 1 / 32
    m = sphere_mesh("aligned", r=r, h_min=hs, grading=0.5)
    P, T, v = m["points"], m["tets"], m["node_value"]
    D = diameters(P, T)
    red = np.abs(quality(P, T) - Q_BCC) < 1e-9
    crossing = (v[T] < 0).any(axis=1) & (v[T] > 0).any(axis=1)
    assert crossing.sum() > 1000
    assert D[crossing].max() <= hs * (1 + 1e-9)
    assert D[red].min() == pytest.approx(hs)  # never below h_min
    # Distance of the tet centroids from the sphere; mean size per distance band grows.
    d = np.abs(np.linalg.norm(P[T].mean(axis=1) - C, axis=1) - r)
    bands = np.arange(0, 0.25, 0.025)
    means = [D[(d >= b) & (d < b + 0.025)].mean() for b in bands]
    assert all(m2 >= m1 * 0.98 for m1, m2 in zip(means, means[1:])), means
    assert means[-1] > 2.5 * means[0]


def test_grading_controls_the_size_growth():
    n = {g: len(sphere_mesh("aligned", grading=g)["tets"]) for g in (0.25, 1.0, 4.0)}
    assert n[0.25] > n[1.0] > n[4.0]


def test_h_surface_coarser_than_h_min():
    m = sphere_mesh("aligned", h_min=1 / 32, h_surface=1 / 16)
    # a / 2^3 = h_min: reachable by roughness and by thin features, of which a sphere whose
    # radius is many surface tets has none, so every surface tet stays at h_surface
    assert m["levels"] == 3
    P, T, v = m["points"], m["tets"], m["node_value"]
    crossing = (v[T] < 0).any(axis=1) & (v[T] > 0).any(axis=1)
    assert diameters(P, T)[crossing].max() == pytest.approx(1 / 16)
    assert diameters(P, T)[crossing].min() == pytest.approx(1 / 16)


def test_uniform_refinement_with_zero_grading():
    m = sphere_mesh("rotated", h_min=1 / 8, grading=0.0)
    P, T, L = m["points"], m["tets"], m["tet_level"]
    # Every tet meeting the box is refined to h_min, a BCC tet; coarser ones (and the green
    # closure between them) are children of the lattice's overhang outside the box.
    assert (L == 1).sum() > 0.8 * len(L)
    np.testing.assert_allclose(quality(P, T[L == 1]), Q_BCC, atol=1e-12)
    assert volume_in_box(P, T[L < 1], [0, 0, 0], [1, 1, 1]) < 1e-12


@pytest.mark.parametrize("classify", [True, False])
def test_features_between_nodes_found_by_classify_box(classify):
    """A pore much smaller than the lattice cells, between the lattice nodes: sampled signs miss
    it; the indicator's box classification finds it (a CT scan's small pores)."""
    a = 0.25
    # centre of a BCC tet's face region, away from all lattice nodes (multiples of a/2)
    ind = _core_testing.SphereIndicator([0.3, 0.41, 0.37], 0.02, classify=classify)
    m = _core_testing.build_template(ind, [0, 0, 0], [1, 1, 1], dict(h_max=a, h_min=a / 16))
    v = m["node_value"]
    if classify:
        assert m["tet_level"].max() == 4
        assert (v < 0).any()  # the refined lattice now samples the pore
        T, P = m["tets"], m["points"]
        crossing = (v[T] < 0).any(axis=1) & (v[T] > 0).any(axis=1)
        assert crossing.sum() > 0
        assert diameters(P, T)[crossing].max() <= a / 16 * (1 + 1e-9)
    else:
        assert (v > 0).all()
        assert m["tet_level"].max() == 0


def test_csg_sphere_template(tmp_path):
    from mesher.domain import CsgDomain
    dom = CsgDomain({"box": {"min": [0, 0, 0], "max": [1, 1, 1]},
                     "shape": {"sphere": {"center": C, "radius": 0.3}}})
    m = _core_testing.build_template(dom.indicator(), *dom.box, dict(h_max=0.25, h_min=1 / 16))
    check_conforming(m["points"], m["tets"])
    q = quality(m["points"], m["tets"])
    assert np.min(np.abs(q[:, None] - np.array(Q_TEMPLATE)), axis=1).max() < 5e-5


def test_ct_crop_template(ct_dir):
    tifffile = pytest.importorskip("tifffile")
    from mesher.domain import InsideRule, VoxelDomain
    vol = tifffile.imread(ct_dir / "berea_128.tif")[:32, :32, :32]
    dom = VoxelDomain(vol, rule=InsideRule("threshold", threshold=127, phase="below"))
    m = _core_testing.build_template(dom.indicator(), *dom.box, dict(h_max=8, h_min=2, threads=2))
    P, T, v = m["points"], m["tets"], m["node_value"]
    check_conforming(P, T)
    crossing = (v[T] < 0).any(axis=1) & (v[T] > 0).any(axis=1)
    c = P[T].mean(axis=1)
    in_box = np.all((c > 0) & (c < 32), axis=1)  # the lattice overhang outside is not refined
    assert (crossing & in_box).sum() > 3000
    assert diameters(P, T)[crossing & in_box].max() <= 2 + 1e-9
    np.testing.assert_array_equal(v, dom.indicator().values(P))


def test_options_errors():
    ind = _core_testing.SphereIndicator(C, 0.3)
    box = ([0, 0, 0], [1, 1, 1])
    with pytest.raises(ValueError, match="unknown core option 'hmax'"):
        _core_testing.build_template(ind, *box, dict(hmax=0.1))
    with pytest.raises(ValueError, match="orientation"):
        _core_testing.build_template(ind, *box, dict(h_max=0.25, orientation="diagonal"))
    with pytest.raises(ValueError, match="h_min"):
        _core_testing.build_template(ind, *box, dict(h_max=0.25, h_min=0.5))
    with pytest.raises(ValueError, match="h_max: expected a number"):
        _core_testing.build_template(ind, *box, dict(h_max="big"))
    with pytest.raises(ValueError, match="empty"):
        _core_testing.build_template(ind, [0, 0, 0], [1, 0, 1], dict(h_max=0.25))
    # None = unset; the core takes the sizes resolved (mesher.sizing owns their defaults)
    with pytest.raises(ValueError, match="h_max is not set"):
        _core_testing.build_template(ind, *box, dict(h_max=None, h_min=None, h_surface=None,
                                                     roughness=None, max_tets=None))
    with pytest.raises(ValueError, match="h_min is not set"):
        _core_testing.build_template(ind, *box, dict(h_max=0.125, h_min=None))
    with pytest.raises(ValueError, match="roughness_voxel is not set"):
        _core_testing.build_template(ind, *box, dict(h_max=0.125, h_min=1 / 64, roughness=0.1))
    sizes = resolve_sizes([1, 1, 1], None, h_max=None, h_min=None)
    m = _core_testing.build_template(ind, *box, dict(sizes, roughness=None, max_tets=None,
                                                     material="both"))
    assert m["a"] == pytest.approx(1 / 8) and m["levels"] == 3


def test_max_tets_is_a_limit_error():
    with pytest.raises(_core.CoreLimitError, match="max_tets"):
        sphere_mesh(max_tets=5000)


def test_progress_reports_and_cancels():
    seen = []
    m = _core_testing.build_template(_core_testing.SphereIndicator(C, 0.3), [0, 0, 0], [1, 1, 1],
                             dict(h_max=0.25, h_min=1 / 32), lambda s, f: seen.append((s, f)))
    assert len(m["tets"]) > 0
    assert {s for s, _ in seen} == {"refine"}
    fr = [f for _, f in seen]
    assert fr[0] == 0.0 and fr[-1] == 1.0 and fr == sorted(fr) and len(fr) >= 6
    with pytest.raises(_core.CoreCancelled):
        _core_testing.build_template(_core_testing.SphereIndicator(C, 0.3), [0, 0, 0], [1, 1, 1],
                             dict(h_max=0.25, h_min=1 / 32), lambda s, f: f < 0.3)

    class Boom(Exception):
        pass

    def explode(s, f):
        if f > 0.3:
            raise Boom("from the callback")

    with pytest.raises(Boom):
        _core_testing.build_template(_core_testing.SphereIndicator(C, 0.3), [0, 0, 0], [1, 1, 1],
                             dict(h_max=0.25, h_min=1 / 32), explode)


@pytest.mark.parametrize("case", ["sphere_rotated", "torus_outside", "ct_crop"])
def test_template_is_the_same_on_any_thread_count(case, ct_dir):
    """The refinement gives the same nodes in the same order and the same tets for 1, 2 and 3
    threads. Each case has several blocks of 2^16 red tets, so the green closure is split."""
    if case == "sphere_rotated":
        ind, box = _core_testing.SphereIndicator(C, 0.3), ([0, 0, 0], [1, 1, 1])
        opts = dict(h_max=0.125, h_min=1 / 64, orientation="rotated")
    elif case == "torus_outside":
        from mesher.domain import CsgDomain
        dom = CsgDomain({"box": {"min": [0, 0, 0], "max": [1, 1, 1]},
                         "shape": {"torus": {"center": C, "axis": [0.3, 0.2, 1], "major": 0.3,
                                             "minor": 0.1}}})
        ind, box = dom.indicator(), dom.box
        opts = dict(h_max=0.125, h_min=1 / 64, material="outside")
    else:
        tifffile = pytest.importorskip("tifffile")
        from mesher.domain import InsideRule, VoxelDomain
        vol = tifffile.imread(ct_dir / "berea_128.tif")[:48, :48, :48]
        dom = VoxelDomain(vol, rule=InsideRule("threshold", threshold=127, phase="below"))
        ind, box = dom.indicator(), dom.box
        opts = dict(h_max=8, h_min=1)
    runs = [_core_testing.build_template(ind, *box, dict(opts, threads=t)) for t in (1, 2, 3)]
    assert runs[0]["info"]["n_red_tets"] > 3 * 65536
    for m in runs[1:]:
        for key in ("points", "tets", "tet_level", "node_value", "node_box"):
            np.testing.assert_array_equal(m[key], runs[0][key], err_msg=key)
        assert m["info"] == runs[0]["info"]
