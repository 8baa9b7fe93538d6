"""Local surface roughness sigma (paper §4): 0 for a plane, the same for equal tets anywhere on a
sphere (and equal to the RMS sag of a spherical cap), and on a real CT crop TooBig refines the
surface tets whose sigma exceeds roughness * D."""
import numpy as np
import pytest

from mesher import _core_testing
from mesher.sizing import resolve_sizes
from test_refine_checks import check_conforming, diameters, edge_level_spread, quality

# A regular BCC tet centred at 0 with diameter 1 (long edges of length 1).
BCC = np.array([[0, 0, 0], [2, 0, 0], [1, 1, 1], [1, -1, 1]], float)
BCC = (BCC - BCC.mean(axis=0)) / 2


def rotation(rng):
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return q * np.sign(np.linalg.det(q))


def placed(D, centre, rng):
    return np.ascontiguousarray(D * BCC @ rotation(rng).T + centre)


def test_sigma_is_zero_for_a_plane():
    rng = np.random.default_rng(7)
    for _ in range(8):
        n = rng.normal(size=3)
        p0 = rng.uniform(0.3, 0.7, size=3)
        ind = _core_testing.PlaneIndicator(list(p0), list(n))
        D = rng.uniform(0.05, 0.2)
        r = _core_testing.roughness(ind, placed(D, p0 + rng.normal(size=3) * 0.05 * D, rng), D / 12)
        assert r["crossing"] and r["n"] > 100
        assert r["sigma"] < 1e-8 * D
        # Q lies on the plane
        assert abs(np.dot(np.array(r["center"]) - p0, n / np.linalg.norm(n))) < 1e-6 * D


def test_sigma_is_zero_off_the_surface():
    ind = _core_testing.PlaneIndicator([0, 0, 0.5], [0, 0, 1.0])
    r = _core_testing.roughness(ind, placed(0.1, [0.5, 0.5, 0.8], np.random.default_rng(0)), 0.01)
    assert not r["crossing"] and r["sigma"] == 0 and r["n"] == 0


def test_sigma_is_the_same_for_equal_tets_anywhere_on_a_sphere():
    """The paper's claim for a spherical surface; and sigma is the RMS sag of the cap of radius
    D/2 around Q: z = rho^2 / (2 R) over the disc gives sigma = (D/2)^2 / (sqrt(48) R)."""
    rng = np.random.default_rng(3)
    R, D = 0.4, 0.1
    c = np.array([0.5, 0.5, 0.5])
    ind = _core_testing.SphereIndicator(list(c), R)
    sig = []
    for _ in range(10):
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        # the tet's centre near the surface, anywhere, in any orientation
        r = _core_testing.roughness(ind, placed(D, c + (R + rng.uniform(-0.2, 0.2) * D) * d, rng), D / 20)
        assert abs(np.linalg.norm(np.array(r["center"]) - c) - R) < 1e-7  # Q on the sphere
        assert r["radius"] == pytest.approx(D / 2)
        sig.append(r["sigma"])
    sig = np.array(sig)
    assert sig.max() / sig.min() < 1.05
    assert sig.mean() == pytest.approx((D / 2) ** 2 / (np.sqrt(48) * R), rel=0.05)


def test_sigma_grows_with_curvature_and_size():
    rng = np.random.default_rng(5)
    c = np.array([0.5, 0.5, 0.5])

    def sigma(R, D):
        ind = _core_testing.SphereIndicator(list(c), R)
        return _core_testing.roughness(ind, placed(D, c + np.array([R, 0, 0]), rng), D / 20)["sigma"]

    assert sigma(0.2, 0.1) > 1.8 * sigma(0.4, 0.1)  # ~ 1/R
    assert sigma(0.4, 0.1) > 3.5 * sigma(0.4, 0.05)  # ~ D^2


@pytest.fixture(scope="module")
def berea32(ct_dir):
    tifffile = pytest.importorskip("tifffile")
    from mesher.domain import InsideRule, VoxelDomain
    vol = tifffile.imread(ct_dir / "berea_128.tif")[32:64, 32:64, 32:64]
    return VoxelDomain(vol, rule=InsideRule("threshold", threshold=127, phase="below"))


def test_roughness_refines_where_sigma_is_large_on_a_ct_crop(berea32):
    ind = berea32.indicator()
    lo, hi = berea32.box
    base = dict(h_max=8, h_min=2, h_surface=4, threads=2)
    A = _core_testing.build_template(ind, lo, hi, base)
    rough = 0.07
    # the sample's voxel is the scan's own voxel (mesher.sizing resolves it, the core takes it)
    voxel = resolve_sizes(np.subtract(hi, lo), berea32.voxel_size, h_max=8, h_min=2)["roughness_voxel"]
    B = _core_testing.build_template(ind, lo, hi, dict(base, roughness=rough, roughness_voxel=voxel))
    assert B["info"]["roughness_voxel"] == 1.0
    assert len(B["tets"]) > 1.3 * len(A["tets"])
    PB, TB = B["points"], B["tets"]
    check_conforming(PB, TB)
    assert edge_level_spread(TB, B["tet_level"], len(PB)) <= 1
    # A's surface tets of diameter h_surface are the ones TooBig judged by sigma in B.
    P, T, v = A["points"], A["tets"], A["node_value"]
    crossing = (v[T] < 0).any(axis=1) & (v[T] > 0).any(axis=1)
    cen = P[T].mean(axis=1)
    inside = np.all((cen > np.array(lo)) & (cen < np.array(hi)), axis=1)
    red = np.abs(quality(P, T) - 0.9) < 1e-9
    D = diameters(P, T)
    sel = np.flatnonzero(crossing & inside & red & (np.abs(D - 4) < 1e-9))
    assert len(sel) > 300
    sigma = np.array([_core_testing.roughness(ind, np.ascontiguousarray(P[T[i]]), 1.0)["sigma"] for i in sel])
    # Red-refined in B iff all six edge midpoints of the A tet are nodes of B (a green split
    # of it would use at most three).
    nodes = {tuple(x) for x in np.round(PB * 4).astype(np.int64)}
    mids = [(P[T[sel, i]] + P[T[sel, j]]) / 2 for i, j in
            ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3))]
    refined = np.array([all(tuple(np.round(m[k] * 4).astype(np.int64)) in nodes for m in mids)
                        for k in range(len(sel))])
    high = sigma > rough * 4
    assert 0.1 < high.mean() < 0.9
    assert refined[high].all()  # every rough tet was refined
    assert sigma[refined].mean() > 1.3 * sigma[~refined].mean()
    assert refined[~high].mean() < 0.5  # smooth ones mostly not (2:1 and closability add some)
    # and the refined surface reaches below h_surface
    vb = B["node_value"]
    cb = (vb[TB] < 0).any(axis=1) & (vb[TB] > 0).any(axis=1)
    assert diameters(PB, TB)[cb].min() == pytest.approx(2.0)
    # without roughness, only the thin-feature test (too_big.cpp, mark_thin) takes surface tets
    # below h_surface, to h_min (on this scan, with its grains and throats of a voxel or two,
    # about 60 % of them at h_surface = 4 voxels)
    DA = D[crossing & inside & red]  # the red (BCC) tets: green ones have other diameters
    assert A["info"]["n_refined_thin"] > 0
    assert set(np.round(DA, 9)) == {2.0, 4.0}


def test_roughness_voxel_option(berea32):
    ind = berea32.indicator()
    m = _core_testing.build_template(ind, *berea32.box, dict(h_max=8, h_min=2, h_surface=4, roughness=0.07,
                                                     roughness_voxel=0.5))
    assert m["info"]["roughness_voxel"] == 0.5
    with pytest.raises(ValueError, match="roughness_voxel"):
        _core_testing.build_template(ind, *berea32.box, dict(h_max=8, roughness_voxel=-1))
