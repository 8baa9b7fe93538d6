"""Optimization-based smoothing (paper §3.4): never lowers the minimum q, raises the mean q, keeps
surface nodes on the surface and box nodes on their faces, never moves nodes of unsplit BCC tets,
and gives the same mesh on one thread or two (colour-parallel sweeps)."""
from __future__ import annotations

import numpy as np
import pytest
import tifffile

from mesher import _core_testing
from mesher.domain import CsgDomain, InsideRule, VoxelDomain

from meshcheck_helpers import bcc_template, check_mesh, mesh_volume, quality_summary, tet_quality

UNIT = ([0.0, 0.0, 0.0], [1.0, 1.0, 1.0])
HOLES = {"difference": [
    {"box": {"min": [-1, -1, -1], "max": [2, 2, 2]}},
    {"spheres": {"centers": [[0, 0.5, 0.5], [0.5, 0.5, 0.5], [1, 1, 1]], "radii": [0.25, 0.2, 0.3]}}]}


def pair(ind, box, a, rotated=False, **opts):
    """The same conformed template without and with smoothing."""
    p, t, nb = bcc_template(box[0], box[1], a, rotated=rotated)
    out = []
    for it in (0, opts.pop("smooth_iterations", 4)):
        out.append(_core_testing.conform_template(p, t, nb, ind, list(box[0]), list(box[1]),
                                           dict(opts, smooth_iterations=it)))
    return out


def assert_improves(m0, m1):
    assert np.array_equal(m0["tets"], m1["tets"]), "smoothing must not change the connectivity"
    q0, q1 = quality_summary(m0), quality_summary(m1)
    assert q1["min_q"] >= q0["min_q"]
    assert q1["mean_q"] > q0["mean_q"]
    assert m1["info"]["smooth_moves"] > 0
    return q0, q1


def test_sphere_smoothing_raises_mean_and_keeps_min():
    dom = CsgDomain({"box": {"min": UNIT[0], "max": UNIT[1]},
                     "shape": {"sphere": {"center": [0.5, 0.5, 0.5], "radius": 0.3}}})
    ind = dom.indicator()
    m0, m1 = pair(ind, UNIT, 0.025)
    assert_improves(m0, m1)
    check_mesh(m1, ind, UNIT)  # surface nodes still on the sphere
    # nodes whose tets are all unsplit BCC tets (q = 0.9) have not moved
    q = tet_quality(m0["points"], m0["tets"])
    low = np.zeros(len(m0["points"]), bool)
    low[m0["tets"][q < 0.9 - 1e-9].ravel()] = True
    assert np.array_equal(m0["points"][~low], m1["points"][~low])
    assert not np.array_equal(m0["points"][low], m1["points"][low])


@pytest.mark.parametrize("rotated", [False, True])
def test_box_nodes_stay_on_faces_edges_and_corners(rotated):
    dom = CsgDomain({"box": {"min": UNIT[0], "max": UNIT[1]}, "shape": HOLES})
    ind = dom.indicator()
    m0, m1 = pair(ind, UNIT, 0.05, rotated=rotated, material="both")
    assert_improves(m0, m1)
    check_mesh(m1, ind, UNIT)  # box patches exactly on their planes, surface nodes on spheres
    assert mesh_volume(m1, 0) + mesh_volume(m1, 1) == pytest.approx(1.0, abs=1e-9)
    # corners are fixed
    p0, p1 = m0["points"], m1["points"]
    corner = np.sum((p0 == 0) | (p0 == 1), axis=1) == 3
    assert corner.sum() == 8 and np.array_equal(p0[corner], p1[corner])


def test_same_mesh_on_one_or_two_threads():
    ind = _core_testing.SpheresIndicator([0.5, 0.5, 0.5], [0.3])
    p, t, nb = bcc_template(*UNIT, 0.05)
    m1 = _core_testing.conform_template(p, t, nb, ind, *UNIT, {"threads": 1})
    m2 = _core_testing.conform_template(p, t, nb, ind, *UNIT, {"threads": 2})
    assert np.array_equal(m1["points"], m2["points"])


def test_exponent_option_is_used():
    ind = _core_testing.SpheresIndicator([0.5, 0.5, 0.5], [0.3])
    p, t, nb = bcc_template(*UNIT, 0.05)
    m3 = _core_testing.conform_template(p, t, nb, ind, *UNIT, {"smooth_exponent": 3})
    m1 = _core_testing.conform_template(p, t, nb, ind, *UNIT, {"smooth_exponent": 1})
    assert not np.array_equal(m1["points"], m3["points"])
    for m in (m1, m3):
        check_mesh(m, ind, UNIT)


def test_berea_crop_smoothing_raises_mean_and_keeps_min(ct_dir):
    vol = tifffile.imread(ct_dir / "berea_128.tif")
    crop = np.ascontiguousarray(vol[32:64, 32:64, 32:64])
    dom = VoxelDomain(crop, rule=InsideRule("threshold", threshold=127.5, phase="below"))
    lo, hi = dom.box
    ind = dom.indicator()
    m0, m1 = pair(ind, (lo, hi), 1.0)
    q0, q1 = assert_improves(m0, m1)
    check_mesh(m1, ind, (lo, hi), surface_tol=1e-4)
    frac = mesh_volume(m1) / np.prod(np.subtract(hi, lo))
    assert abs(frac - dom.voxel_fraction()) < 0.02


def _berea_crop(ct_dir, n=32):
    vol = tifffile.imread(ct_dir / "berea_128.tif")
    crop = np.ascontiguousarray(vol[32:32 + n, 32:32 + n, 32:32 + n])
    dom = VoxelDomain(crop, rule=InsideRule("threshold", threshold=127.5, phase="below"))
    return dom, dom.box


def test_voxel_smoothing_same_on_one_or_two_threads(ct_dir):
    # surface nodes (regula falsi on the voxel indicator), the wake stamps written by the moving
    # nodes and the skip of good stars must not depend on how the colours are shared out
    dom, (lo, hi) = _berea_crop(ct_dir)
    ind = dom.indicator()
    p, t, nb = bcc_template(lo, hi, 1.0)
    m1 = _core_testing.conform_template(p, t, nb, ind, list(lo), list(hi), {"threads": 1})
    m2 = _core_testing.conform_template(p, t, nb, ind, list(lo), list(hi), {"threads": 2})
    assert m1["info"]["smooth_moves"] > 0
    assert np.array_equal(m1["points"], m2["points"])


def test_later_sweeps_still_raise_mean_q(ct_dir):
    # the sweeps after the first visit only woken nodes of stars that are not yet good: they must
    # still improve the mesh, and the line search's early stop must not cost the minimum
    dom, (lo, hi) = _berea_crop(ct_dir)
    ind = dom.indicator()
    _, one = pair(ind, (lo, hi), 1.0, smooth_iterations=1)
    m0, four = pair(ind, (lo, hi), 1.0, smooth_iterations=4)
    q0, q1, q4 = quality_summary(m0), quality_summary(one), quality_summary(four)
    assert q4["mean_q"] > q1["mean_q"] > q0["mean_q"]
    assert q4["min_q"] >= q0["min_q"] and q1["min_q"] >= q0["min_q"]
    assert four["info"]["smooth_moves"] > one["info"]["smooth_moves"]
    check_mesh(four, ind, (lo, hi), surface_tol=1e-4)
