"""The box as part of the boundary: where the object's surface meets a box face, and at the box
edges and corners. A cylinder whose caps lie on box faces gets its exact cap area; every node of
a box patch lies bitwise on its plane, every node of two box patches on their edge, none outside
the box; and the shapes cut by the box at angles well above the floor keep the CSG floor of the
dihedral angle (docs/guarantees.md) at the box as in the interior."""
from __future__ import annotations

import math

import numpy as np
import pytest

import mesher
from mesher.domain import CsgDomain
from tests.mesher.meshcheck_helpers import (box_violations, check_mesh, patch_area,
                                            quality_summary)

DIHEDRAL_FLOOR_CSG = 10.0
BOX = {"min": [0.0, 0.0, 0.0], "max": [1.0, 0.8, 0.9]}
R = 0.3
CYLINDER = {"cylinder": {"p0": [-0.5, 0.4, 0.45], "p1": [1.5, 0.4, 0.45], "radius": R}}
# shapes that cross box faces and edges at angles far from 0 (none is tangent to a face)
CUTS = {
    "sphere_on_face": {"sphere": {"center": [0.5, 0.4, 0.0], "radius": 0.35}},
    "sphere_on_edge": {"sphere": {"center": [1.0, 0.4, 0.0], "radius": 0.3}},
    "cylinder_caps": CYLINDER,
    "torus_on_face": {"torus": {"center": [0.5, 0.4, 0.9], "axis": [1, 0, 0], "major": 0.25,
                                "minor": 0.1}},
}


def _mesh(shape, **opts):
    domain = CsgDomain({"box": BOX, "shape": shape})
    mesh = mesher.generate(domain, {"threads": 1, **opts})
    return {k: getattr(mesh, k) for k in ("points", "tets", "region", "faces", "face_patch",
                                          "face_region")}, domain


@pytest.mark.parametrize("orientation", ["aligned", "rotated"])
@pytest.mark.parametrize("h_max", [None, 0.2])
def test_cylinder_caps_on_box_faces_have_the_exact_area(orientation, h_max):
    opts = {"orientation": orientation}
    if h_max:
        opts["h_max"] = h_max
    m, _ = _mesh(CYLINDER, **opts)
    for patch in (1, 2):  # xmin, xmax
        area = patch_area(m, patch)
        assert abs(area / (math.pi * R * R) - 1) < 0.005, (patch, area)


@pytest.mark.parametrize("material", ["inside", "outside", "both"])
@pytest.mark.parametrize("orientation", ["aligned", "rotated"])
@pytest.mark.parametrize("name", list(CUTS))
def test_box_patch_nodes_lie_bitwise_on_their_planes(name, orientation, material):
    m, domain = _mesh(CUTS[name], orientation=orientation, material=material)
    bad = box_violations(m, domain.box)
    assert bad == {"outside": 0, "max_out": 0.0, "off_plane": 0, "off_edge": 0}
    # and the check has something to check: the box patches hold nodes on every face the
    # meshed material touches
    lo, hi = (np.asarray(c, float) for c in domain.box)
    pts = m["points"]
    for k in range(6):
        nodes = np.unique(m["faces"][m["face_patch"] == k + 1])
        c = (lo, hi)[k % 2][k // 2]
        assert np.all(pts[nodes, k // 2] == c)


ALIGNED_FLOOR_CASES = [(n, "aligned", mat) for n in CUTS for mat in ("inside", "outside", "both")]
ROTATED_FLOOR_CASES = [(n, "rotated", "inside")
                       for n in ("sphere_on_face", "sphere_on_edge", "cylinder_caps")]


@pytest.mark.parametrize("name,orientation,material", ALIGNED_FLOOR_CASES + ROTATED_FLOOR_CASES)
def test_shapes_cut_by_the_box_keep_the_dihedral_floor(name, orientation, material):
    m, _ = _mesh(CUTS[name], orientation=orientation, material=material)
    check_mesh(m)
    q = quality_summary(m)
    assert q["min_dihedral"] >= DIHEDRAL_FLOOR_CSG, q


BIG_SPHERE = {"sphere": {"center": [0.5, 0.4, 0.45], "radius": 0.6}}


@pytest.mark.parametrize("shape", [pytest.param(CUTS[n], id=n) for n in CUTS] + [
    pytest.param(BIG_SPHERE, id="big_sphere")])
def test_material_both_fills_the_box_exactly_on_the_rotated_lattice(shape):
    """The rotated lattice's plane clips used to drag the lattice's jagged outer boundary into
    the box where they moved a node of it: a dent of one tet at a box edge (1.6e-5 of the
    volume, next to it a tet of 5.5 degrees), on every shape leaving that corner to region 1;
    the sphere over all the box edges had one of 3.2e-7 at another edge."""
    from tests.mesher.meshcheck_helpers import tet_volumes
    m, _ = _mesh(shape, orientation="rotated", material="both")
    assert tet_volumes(m["points"], m["tets"]).sum() == pytest.approx(0.72, rel=1e-12)
