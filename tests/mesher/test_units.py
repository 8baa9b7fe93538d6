"""The length unit (docs/design.md §6): the same input in other units gives the same mesh in
those units and nothing else. A real crop of a scan (tests/data/ct/berea_128.tif) at voxel
spacings from 1e-9 to 1e9, and a CSG shape in a box of those sizes, with every length option
scaled with it: the same tets (connectivity, regions, boundary faces and patches), the nodes at
the spacing-1 nodes times the scale, volumes times s^3, areas times s^2, the same qualities and
dihedral angles. Powers of two scale exactly in floating point, so there the nodes and every
measure are the spacing-1 ones bit for bit."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import tifffile

from mesher import compute_stats, generate
from mesher.domain import CsgDomain, InsideRule, VoxelDomain
from meshcheck_helpers import FACES, check_mesh, tet_quality, tet_volumes

DATA = Path(__file__).resolve().parents[1] / "data" / "ct" / "berea_128.tif"
DECIMAL = (1e-9, 1e-6, 1e-3, 1e3, 1e6, 1e9)
POWERS_OF_TWO = (2.0 ** -30, 2.0 ** -7, 2.0 ** 5, 2.0 ** 33)
#: relative error of a node against the spacing-1 node times s: the rounding of the map from
#: voxel units (one multiplication and one addition), far below any mesh feature
NODE_RTOL = 1e-14


@pytest.fixture(scope="module")
def crop():
    return np.ascontiguousarray(tifffile.imread(DATA)[:32, :32, :32])


def berea(crop, s, origin_voxels=(0.0, 0.0, 0.0)):
    d = VoxelDomain(crop, (s, s, s), tuple(o * s for o in origin_voxels),
                    InsideRule("threshold", threshold=127.5, phase="below"))
    # a size that is not a power of two of the voxel, and one the default (8 voxels) gives
    return generate(d, {"h_max": 8 * s, "h_min": 1.5 * s, "h_surface": 1.5 * s, "material": "both",
                        "threads": 1})


def csg(s, smooth_iterations=4):
    """A box with a ball and a ring cut out, the box of the domain s by 1.2 s by s. (The
    numbers are chosen with no node exactly on a surface: such a node is on it at one length
    unit and off it by a rounding error at another, docs/design.md §6.)"""
    spec = {"box": {"min": [0, 0, 0], "max": [s, 1.2 * s, s]},
            "shape": {"difference": [
                {"box": {"min": [0.103 * s, 0.157 * s, 0.111 * s], "max": [0.893 * s, 1.041 * s, 0.907 * s]}},
                {"sphere": {"center": [0.5013 * s, 0.6029 * s, 0.4711 * s], "radius": 0.3317 * s}},
                {"torus": {"center": [0.5013 * s, 0.6029 * s, 0.4987 * s], "axis": [0, 0, 1],
                           "major": 0.3817 * s, "minor": 0.0731 * s}}]}}
    return generate(CsgDomain(spec), {"h_max": 0.2 * s, "h_min": 0.05 * s, "material": "both",
                                      "smooth_iterations": smooth_iterations, "threads": 1})


def same_mesh(m, ref, s, exact, node_tol=NODE_RTOL, measure_rel=1e-12, extreme_rel=None):
    """m is ref in units s times larger: assert it, property by property. ``exact``: bit for
    bit; else nodes within node_tol of the mesh's size, volumes, areas and the statistics of q
    within measure_rel (relative) and the histograms up to values on a bin edge."""
    assert m.n_tets == ref.n_tets and m.n_points == ref.n_points, (m.n_tets, ref.n_tets)
    for k in ("tets", "region", "faces", "face_patch", "face_region"):
        np.testing.assert_array_equal(getattr(m, k), getattr(ref, k), err_msg=k)
    if exact:
        np.testing.assert_array_equal(m.points, ref.points * s)
    else:
        size = float(np.abs(ref.points).max())
        np.testing.assert_allclose(m.points, ref.points * s, rtol=0, atol=node_tol * size * s)
    check_mesh(m.__dict__)
    lo, hi = (np.asarray(m.info["box"][k]) for k in ("min", "max"))
    assert (m.points >= lo).all() and (m.points <= hi).all()  # exactly: no node outside the box
    for pid, axis, end in ((1, 0, lo), (2, 0, hi), (3, 1, lo), (4, 1, hi), (5, 2, lo), (6, 2, hi)):
        on_face = np.unique(m.faces[m.face_patch == pid])
        assert (m.points[on_face, axis] == end[axis]).all(), pid
    v, v1 = tet_volumes(m.points, m.tets), tet_volumes(ref.points, ref.tets)
    assert v.min() > 0
    q, q1 = tet_quality(m.points, m.tets), tet_quality(ref.points, ref.tets)
    st, st1 = compute_stats(m), compute_stats(ref)
    rel = 0 if exact else measure_rel
    if exact:
        np.testing.assert_array_equal(v, v1 * s ** 3)
        np.testing.assert_array_equal(q, q1)
    elif node_tol == NODE_RTOL:
        np.testing.assert_allclose(v, v1 * s ** 3, rtol=1e-9)
        np.testing.assert_allclose(q, q1, rtol=1e-9)
    assert st["volume"] == pytest.approx(st1["volume"] * s ** 3, rel=1e-12 if not exact else 0)
    for name, g in st1["regions"].items():
        assert st["regions"][name]["volume"] == pytest.approx(g["volume"] * s ** 3, rel=rel), name
    for p, d in st1["patches"].items():
        assert st["patches"][p]["n_faces"] == d["n_faces"]
        assert st["patches"][p]["area"] == pytest.approx(d["area"] * s ** 2, rel=rel), p
    for k in ("min", "mean", "median"):
        assert st["quality"][k] == pytest.approx(st1["quality"][k], rel=rel, abs=0), k
    for k in ("min", "mean", "max"):
        # (the extremes are single tets: extreme_rel, when given, bounds them instead)
        tol = extreme_rel if extreme_rel is not None and k != "mean" else rel
        assert st["diameter"][k] == pytest.approx(st1["diameter"][k] * s, rel=tol), k
    if node_tol != NODE_RTOL:
        return  # the nodes differ by more than rounding: the histograms' counts may too
    for k in ("min", "max"):
        assert st["dihedral_deg"][k] == pytest.approx(st1["dihedral_deg"][k], rel=rel, abs=0), k
    for key, values in (("quality", q1), ("dihedral_deg", dihedral_angles(ref.points, ref.tets))):
        h, h1 = st[key]["histogram"], st1[key]["histogram"]
        assert h["bin_edges"] == h1["bin_edges"]
        if exact:
            assert h["counts"] == h1["counts"], key
        else:  # a value on a bin edge (q = 0.9 of a BCC tet, its 90 degrees) falls either way
            edges = np.asarray(h1["bin_edges"])
            on_edge = np.abs(values.ravel()[:, None] - edges[None, :]).min(axis=1) <= 1e-9 * edges.max()
            moved = np.abs(np.asarray(h["counts"]) - np.asarray(h1["counts"])).sum()
            assert sum(h["counts"]) == sum(h1["counts"]) and moved <= 2 * on_edge.sum(), key


def dihedral_angles(points, tets):
    """The six dihedral angles of every tet, in degrees (M by 6)."""
    p = points[tets]
    normals = np.stack([np.cross(p[:, b] - p[:, a], p[:, c] - p[:, a]) for a, b, c in FACES], axis=1)
    normals /= np.linalg.norm(normals, axis=2)[:, :, None]
    pairs = [(i, j) for i in range(4) for j in range(i + 1, 4)]
    cos = np.stack([-(normals[:, i] * normals[:, j]).sum(axis=1) for i, j in pairs], axis=1)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    for k in ("min", "mean", "max"):
        # (the extremes are single tets: extreme_rel, when given, bounds them instead)
        tol = extreme_rel if extreme_rel is not None and k != "mean" else rel
        assert st["diameter"][k] == pytest.approx(st1["diameter"][k] * s, rel=tol), k


@pytest.fixture(scope="module")
def berea_ref(crop):
    return berea(crop, 1.0)


@pytest.fixture(scope="module")
def csg_ref():
    return csg(1.0)


@pytest.mark.parametrize("s", DECIMAL)
def test_scan_mesh_scales_with_the_spacing(crop, berea_ref, s):
    same_mesh(berea(crop, s), berea_ref, s, exact=False)


@pytest.mark.parametrize("s", POWERS_OF_TWO)
def test_scan_mesh_at_power_of_two_spacings_is_exact(crop, berea_ref, s):
    same_mesh(berea(crop, s), berea_ref, s, exact=True)


def test_scan_origin_in_voxels_does_not_change_the_mesh(crop):
    """A volume placed 1000.3 voxels away, at spacing 1e-3: the mesh is the spacing-1e-3 mesh
    at origin 0 moved by the origin (the offset is exact in voxel units)."""
    s, o = 1e-3, (1000.25, -37.5, 3.0)
    m, m0 = berea(crop, s, o), berea(crop, s)
    np.testing.assert_array_equal(m.tets, m0.tets)
    size = float(np.abs(m.points).max())
    np.testing.assert_allclose(m.points, m0.points + np.asarray(o) * s, rtol=0, atol=NODE_RTOL * size)


@pytest.fixture(scope="module")
def csg_unsmoothed_ref():
    return csg(1.0, smooth_iterations=0)


@pytest.mark.parametrize("s", DECIMAL)
def test_csg_conformity_scales_with_the_box(csg_unsmoothed_ref, s):
    """Before smoothing, the nodes of a CSG mesh are the spacing-1 nodes times s to the
    bisection's tolerance (2^-20 of an edge): the crossing points are searched on values that
    differ by rounding."""
    same_mesh(csg(s, smooth_iterations=0), csg_unsmoothed_ref, s, exact=False,
              node_tol=2.0 ** -20 * 0.2, measure_rel=1e-9)


@pytest.mark.parametrize("s", DECIMAL)
def test_csg_mesh_scales_with_the_box(csg_ref, s):
    """The same tets; the smoothing's line searches carry those differences on, so nodes move
    by up to a few hundredths of a cell (measured: 2.4 % of h_max on up to a fifth of the
    nodes): region volumes and mean q agree to about 1e-5, the median q to 3e-4; the smallest
    and largest tet diameters, single tets that the rescue sweeps of the smoothing move on for
    up to 16 sweeps, to 3.3e-3."""
    same_mesh(csg(s), csg_ref, s, exact=False, node_tol=0.05 * 0.2, measure_rel=1e-3,
              extreme_rel=1e-2)


@pytest.mark.parametrize("s", POWERS_OF_TWO)
def test_csg_mesh_at_power_of_two_boxes_is_exact(csg_ref, s):
    same_mesh(csg(s), csg_ref, s, exact=True)


@pytest.mark.parametrize("s", (1e-6, 1e6))
def test_anisotropic_scan_with_default_sizes_scales_with_the_spacing(crop, s):
    """Spacings (1, 1.5, 2) s and an origin off the voxel grid, with the sizes left to their
    defaults (derived from the voxel): the same tets, the nodes times s."""
    def mesh(unit):
        d = VoxelDomain(crop[:24, :24, :24].copy(), (unit, 1.5 * unit, 2 * unit),
                        (3 * unit, 0.0, -7.25 * unit),
                        InsideRule("threshold", threshold=127.5, phase="below"))
        return generate(d, {"material": "both", "threads": 1})
    m, ref = mesh(s), mesh(1.0)
    for k in ("tets", "region", "faces", "face_patch"):
        np.testing.assert_array_equal(getattr(m, k), getattr(ref, k), err_msg=k)
    size = float(np.abs(ref.points).max())
    np.testing.assert_allclose(m.points, ref.points * s, rtol=0, atol=NODE_RTOL * size * s)
    assert m.info["core"]["h_max"] == pytest.approx(ref.info["core"]["h_max"] * s, rel=1e-15)
