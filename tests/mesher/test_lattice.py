"""The initial BCC mesh (paper §3.1, Table I): q = 0.9, both orientations, box coverage, the
rotated orientation's lattice-plane x and z faces, exact node_box bits."""
import math

import numpy as np
import pytest

from mesher import _core, _core_testing
from test_refine_checks import (Q_BCC, check_conforming, quality, volume_in_box, volumes)

SQ2 = math.sqrt(2.0)


def uniform(orientation, lo, hi, a, levels=0):
    """A mesh with no surface in the box: the pure lattice, refined `levels` times everywhere."""
    ind = _core_testing.PlaneIndicator([0, 0, -100.0], [0, 0, 1.0])  # everything outside, no surface
    opts = dict(h_max=a, h_min=a / 2**levels, grading=0.0, orientation=orientation)
    if levels:
        # grading 0: target h_surface everywhere, i.e. uniform refinement to a / 2^levels
        opts["h_surface"] = a / 2**levels
    return _core_testing.build_template(ind, lo, hi, opts)


@pytest.mark.parametrize("orientation", ["aligned", "rotated"])
def test_uniform_bcc_mesh_has_q_nine_tenths(orientation):
    m = uniform(orientation, [0, 0, 0], [1, 0.75, 1.25], 0.25)
    q = quality(m["points"], m["tets"])
    assert len(q) > 300
    np.testing.assert_allclose(q, Q_BCC, atol=1e-12)
    assert np.all(m["tet_level"] == 0) and m["levels"] == 0
    # a^3 / 12 per BCC tet
    np.testing.assert_allclose(volumes(m["points"], m["tets"]), 0.25**3 / 12, rtol=1e-12)
    check_conforming(m["points"], m["tets"])


@pytest.mark.parametrize("orientation", ["aligned", "rotated"])
def test_one_red_refinement_keeps_q_nine_tenths(orientation):
    """Subdivision invariance: the eight red children of a BCC tet are BCC tets."""
    m0 = uniform(orientation, [0, 0, 0], [0.5, 0.5, 0.5], 0.25)
    m1 = uniform(orientation, [0, 0, 0], [0.5, 0.5, 0.5], 0.25, levels=1)
    assert len(m1["tets"]) == 8 * len(m0["tets"])
    assert np.all(m1["tet_level"] == 1)
    np.testing.assert_allclose(quality(m1["points"], m1["tets"]), Q_BCC, atol=1e-12)
    np.testing.assert_allclose(volumes(m1["points"], m1["tets"]), 0.125**3 / 12, rtol=1e-12)
    check_conforming(m1["points"], m1["tets"])


def test_aligned_lattice_covers_box_of_whole_cells():
    lo, hi = np.array([0.5, -1.0, 2.0]), np.array([1.5, -0.25, 2.5])  # 4 x 3 x 2 cells of 0.25
    m = uniform("aligned", lo, hi, 0.25)
    P, T = m["points"], m["tets"]
    assert volume_in_box(P, T, lo, hi) == pytest.approx(np.prod(hi - lo), rel=1e-12)
    # It overhangs by less than a cell, and every tet meets the box interior.
    assert np.all(P >= lo - 0.25 - 1e-12) and np.all(P <= hi + 0.25 + 1e-12)
    c = P[T].mean(axis=1)
    assert np.all(np.abs(c - (lo + hi) / 2) < (hi - lo) / 2 + 0.25)


@pytest.mark.parametrize("orientation", ["aligned", "rotated"])
def test_lattice_covers_box_of_any_extent(orientation):
    lo, hi = np.array([0.0, 0.0, 0.0]), np.array([0.61, 0.37, 0.53])
    m = uniform(orientation, lo, hi, 0.2)
    assert volume_in_box(m["points"], m["tets"], lo, hi) == pytest.approx(np.prod(hi - lo), rel=1e-9)


def _straddles(vals, plane, eps):
    return (vals.min(axis=1) < plane - eps) & (vals.max(axis=1) > plane + eps)


def test_rotated_x_and_z_faces_are_lattice_planes():
    """Box x and z extents whole multiples of a/sqrt(2): no tet straddles those faces, so the tets
    touching them (away from the y faces) are unsplit BCC tets, and their nodes carry the bits."""
    a = 0.25
    lo = np.array([0.1, 0.0, -0.2])
    hi = lo + np.array([10 * a / SQ2, 0.63, 9 * a / SQ2])
    ind = _core_testing.SphereIndicator(list((lo + hi) / 2), 0.1)
    m = _core_testing.build_template(ind, lo, hi, dict(h_max=a, h_min=a / 4, grading=4.0, orientation="rotated"))
    P, T, nb = m["points"], m["tets"], m["node_box"]
    assert m["levels"] == 2 and m["tet_level"].max() == 2  # refined near the sphere
    assert (quality(P, T) < 0.8).sum() > 50  # and green tets exist
    X, Y, Z = P[T][..., 0], P[T][..., 1], P[T][..., 2]
    eps = 1e-9 * a
    for vals, plane in ((X, lo[0]), (X, hi[0]), (Z, lo[2]), (Z, hi[2])):
        assert not _straddles(vals, plane, eps).any()
    # Every tet lies inside the box in x and z.
    assert X.min() >= lo[0] and X.max() <= hi[0] and Z.min() >= lo[2] and Z.max() <= hi[2]
    # Nodes on the x/z faces: exact coordinates and the right bits, and only those.
    for bit, axis, val in ((0, 0, lo[0]), (1, 0, hi[0]), (4, 2, lo[2]), (5, 2, hi[2])):
        on = (nb >> bit) & 1 == 1
        assert on.sum() > 10
        assert np.all(P[on, axis] == val)
        assert np.all(np.abs(P[~on, axis] - val) > 1e-6)
    # The tets touching an x or z face away from the y faces are unsplit BCC tets.
    xz = ((nb[T] & 0b110011) != 0).any(axis=1)
    away_y = (Y.min(axis=1) > lo[1]) & (Y.max(axis=1) < hi[1])
    touching = xz & away_y
    assert touching.sum() > 20
    np.testing.assert_allclose(quality(P, T[touching]), Q_BCC, atol=1e-12)
    # The y faces are not lattice planes: tets straddle them.
    assert _straddles(Y, hi[1], eps).any()
    check_conforming(P, T)


def test_aligned_orientation_straddles_box_faces():
    """The contrast (paper §3.1): aligned BCC tets straddle the box's face planes."""
    a = 0.25
    m = uniform("aligned", [0, 0, 0], [1, 1, 1], a)
    P, T = m["points"], m["tets"]
    for axis in range(3):
        assert _straddles(P[T][..., axis], 0.0, 1e-9).any()


def test_aligned_node_box_bits_exact():
    lo, hi = np.array([0.0, 0.0, 0.0]), np.array([1.0, 0.75, 0.6])  # z hi not a lattice plane
    m = uniform("aligned", lo, hi, 0.25, levels=1)
    P, nb = m["points"], m["node_box"]
    for f in range(6):
        axis, val = f // 2, (lo, hi)[f % 2][f // 2]
        on = (nb >> f) & 1 == 1
        assert np.array_equal(on, P[:, axis] == val), f
    assert ((nb >> 5) & 1).sum() == 0  # 0.6 is no multiple of a/4 = 0.0625 (0.6/0.0625 = 9.6)
    assert ((nb >> 4) & 1).sum() > 0 and ((nb >> 1) & 1).sum() > 0


def test_box_too_fine_for_keys_is_a_limit_error():
    ind = _core_testing.PlaneIndicator([0, 0, 0.5], [0, 0, 1.0])
    with pytest.raises(_core.CoreLimitError, match="key range"):
        _core_testing.build_template(ind, [0, 0, 0], [1000.0, 1, 1], dict(h_max=1.0, h_min=1 / 1024))
