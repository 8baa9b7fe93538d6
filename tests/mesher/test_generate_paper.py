"""Paper Tables I-II and §3.1 on the final mesh of the public API (mesher.generate: refinement,
conformity, no smoothing), not only on the refinement template: boundary conformity must leave
every tet away from the boundary as refinement made it, and the rotated lattice's x and z faces
need no split."""
from __future__ import annotations

import math

import numpy as np
import pytest

from mesher.domain import CsgDomain
from test_refine_checks import Q_BCC, Q_TEMPLATE, diameters, quality

generate = pytest.importorskip("mesher.api").generate
SQ2 = math.sqrt(2.0)


def boundary_nodes(mesh) -> np.ndarray:
    on = np.zeros(len(mesh.points), bool)
    on[mesh.faces.ravel()] = True
    return on


@pytest.mark.parametrize("orientation", ["aligned", "rotated"])
def test_graded_mesh_away_from_the_boundary_has_only_table_ii_qualities(orientation):
    """Table II: without smoothing, every tet with no node on the boundary (object surface or
    box) has q in {0.9, 0.474, 0.491, 0.324, 0.508, 0.513}, and every class occurs."""
    dom = CsgDomain({"box": {"min": [0, 0, 0], "max": [1, 1, 1]},
                     "shape": {"sphere": {"center": [0.5, 0.5, 0.5], "radius": 0.3}}})
    m = generate(dom, {"h_max": 0.25, "h_min": 1 / 32, "grading": 1.0,
                       "orientation": orientation, "smooth_iterations": 0})
    away = ~boundary_nodes(m)[m.tets].any(axis=1)
    assert away.sum() > 0.5 * len(m.tets)
    q = quality(m.points, m.tets[away])
    classes = np.array(Q_TEMPLATE)
    nearest = np.argmin(np.abs(q[:, None] - classes), axis=1)
    np.testing.assert_allclose(q, classes[nearest], atol=5e-5)
    assert set(np.unique(nearest)) == set(range(len(classes)))
    # the paper's rounded values, each to its three digits
    for v in (0.474, 0.491, 0.324, 0.508, 0.513):
        assert np.any(np.abs(q - v) < 6e-4), v
    # and the tets that touch the boundary are where the quality changed
    assert np.any(np.min(np.abs(quality(m.points, m.tets[~away])[:, None] - classes), axis=1) > 1e-3)


def test_rotated_tets_at_the_x_and_z_faces_are_unsplit_bcc():
    """§3.1: box x and z extents whole multiples of a/sqrt(2), lattice turned about y: in the final
    mesh the tets with a node on an x or z face, away from the y faces, are unsplit BCC tets
    (q = 0.9, diameter a) although other tets of the mesh were split."""
    a = 0.25
    lo = np.array([0.1, 0.0, -0.2])
    hi = lo + np.array([10 * a / SQ2, 0.63, 9 * a / SQ2])
    c = list((lo + hi) / 2)
    dom = CsgDomain({"box": {"min": list(lo), "max": list(hi)},
                     "shape": {"difference": [{"box": {"min": [-5, -5, -5], "max": [5, 5, 5]}},
                                              {"sphere": {"center": c, "radius": 0.1}}]}})
    m = generate(dom, {"h_max": a, "h_min": a / 4, "grading": 4.0, "orientation": "rotated",
                       "smooth_iterations": 0})
    assert m.info["core"]["tets_split"] > 0 and m.info["core"]["nodes_shifted"] > 0  # the sphere was conformed
    P, T = m.points, m.tets
    Y = P[T][..., 1]
    away_y = (Y.min(axis=1) > lo[1]) & (Y.max(axis=1) < hi[1])
    names = {v: k for k, v in m.patch_names.items()}
    total = 0
    for patch in ("xmin", "xmax", "zmin", "zmax"):
        on = np.zeros(len(P), bool)
        on[m.faces[m.face_patch == names[patch]].ravel()] = True
        touching = on[T].any(axis=1) & away_y
        assert touching.sum() > 10, patch
        np.testing.assert_allclose(quality(P, T[touching]), Q_BCC, atol=1e-12)
        np.testing.assert_allclose(diameters(P, T[touching]), a, rtol=1e-12)
        total += touching.sum()
    # the y faces are not lattice planes: the tets there were cut to the box
    on_y = np.zeros(len(P), bool)
    on_y[m.faces[np.isin(m.face_patch, [names["ymin"], names["ymax"]])].ravel()] = True
    qy = quality(P, T[on_y[T].any(axis=1)])
    assert np.any(np.abs(qy - Q_BCC) > 1e-3)
