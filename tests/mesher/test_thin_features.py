"""Thin features (refine/too_big.cpp, mark_thin): a surface tet between h_surface and h_min whose
edge has its two nodes on one side while the input between them is on the other (a gap, a slot
one voxel wide) is refined, so that each phase of the mesh has the image's components although
the surface tets are otherwise left at h_surface."""
import numpy as np
import pytest
from scipy import ndimage

import mesher
from mesher.domain import InsideRule, VoxelDomain
from mesher.pieces import region_pieces

from meshcheck_helpers import check_mesh


def two_blocks_and_a_slot(n=24):
    """Two blocks of the object one voxel apart (a gap at x = 11), the first cut by a slot one
    voxel wide (at y = 11) into two: three components of the object, one of its complement."""
    a = np.zeros((n, n, n), np.uint8)
    a[2:22, 2:22, 2:11] = 1
    a[2:22, 2:22, 12:22] = 1
    a[2:22, 11, 2:11] = 0
    return a


def _mesh(a, material, **sizes):
    d = VoxelDomain(a, rule=InsideRule("threshold", threshold=0.5, phase="above"))
    return mesher.generate(d, {"threads": 1, "material": material, "min_piece_volume": 0,
                               **sizes})


@pytest.mark.parametrize("material,region,phase", [("inside", 0, 1), ("outside", 1, 0)])
def test_gaps_narrower_than_the_surface_tets_are_resolved(material, region, phase):
    a = two_blocks_and_a_slot()
    image = ndimage.label(a == phase)[1]
    assert image == (3 if phase else 1)
    mesh = _mesh(a, material, h_min=1.0, h_surface=4.0)
    assert region_pieces(mesh)[region]["count"] == image
    assert mesh.info["core"]["n_refined_thin"] > 0
    check_mesh({k: getattr(mesh, k) for k in ("points", "tets", "region", "faces", "face_patch",
                                              "face_region")}, box=((0, 0, 0), (24, 24, 24)))
    # the gaps cost far fewer tets than h_surface = h_min everywhere on the surface
    assert len(mesh.tets) < 0.5 * len(_mesh(a, material, h_min=1.0).tets)


def test_without_room_below_h_surface_the_tets_bridge_the_gaps():
    """h_min = h_surface = 4 voxels: nothing may be refined below the surface tets, whose nodes
    straddle the one-voxel gaps; the object's three components come out as one piece (what the
    thin-feature test prevents where h_min leaves room)."""
    mesh = _mesh(two_blocks_and_a_slot(), "inside", h_min=4.0, h_surface=4.0)
    assert region_pieces(mesh)[0]["count"] == 1
    assert mesh.info["core"]["n_refined_thin"] == 0
