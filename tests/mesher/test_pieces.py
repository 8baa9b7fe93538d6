"""Small face-connected pieces: below ``min_piece_volume`` (default h_min cubed) a piece is dropped
(removed; with material both, joined to the other region) and the statistics say how many and
how much; ``min_piece_volume`` 0 keeps every piece."""
import numpy as np
import pytest

import mesher
from mesher.domain import CsgDomain, InsideRule, VoxelDomain
from mesher.pieces import region_pieces
from mesher.stats import compute_stats

from meshcheck_helpers import check_mesh, mesh_volume

TWO_BALLS = {"box": {"min": [0, 0, 0], "max": [1, 1, 1]},
             "shape": {"union": [{"sphere": {"center": [0.3, 0.5, 0.5], "radius": 0.2}},
                                 {"sphere": {"center": [0.75, 0.5, 0.5], "radius": 0.1}}]}}
SMALL_BALL = 4 / 3 * np.pi * 0.1 ** 3
BIG_BALL = 4 / 3 * np.pi * 0.2 ** 3


def _arrays(mesh):
    return {k: getattr(mesh, k) for k in ("points", "tets", "region", "faces", "face_patch",
                                          "face_region")}


def _by_id(stats):
    return {r["id"]: r for r in stats["regions"].values()}


@pytest.mark.parametrize("material", ["inside", "both"])
def test_pieces_below_the_bound_are_dropped_and_reported(material):
    """The small ball (0.0042) is below min_piece_volume 0.01: it goes (inside) or joins the
    complement (both: the box stays filled); the statistics count it with its tets and volume."""
    keep = mesher.generate(CsgDomain(TWO_BALLS), {"material": material, "threads": 1,
                                                  "min_piece_volume": 0})
    mesh = mesher.generate(CsgDomain(TWO_BALLS), {"material": material, "threads": 1,
                                                  "min_piece_volume": 0.01})
    d = _arrays(mesh)
    check_mesh(d, box=((0, 0, 0), (1, 1, 1)))
    assert region_pieces(mesh)[0]["count"] == 1
    assert mesh_volume(d, 0) == pytest.approx(BIG_BALL, rel=0.01)
    s = _by_id(compute_stats(mesh))
    dropped = s[0]["pieces"]["dropped"]
    small_tets = int(((keep.region == 0)
                      & (keep.points[keep.tets[:, 0], 0] > 0.55)).sum())
    assert dropped["count"] == 1 and dropped["tets"] == small_tets
    assert dropped["volume"] == pytest.approx(SMALL_BALL, rel=0.03)
    assert dropped["volume"] == pytest.approx(mesh_volume(_arrays(keep), 0) - mesh_volume(d, 0),
                                              rel=1e-9)
    if material == "both":
        assert mesh_volume(d) == pytest.approx(1.0, abs=1e-9)
        assert s[1]["pieces"] == {**s[1]["pieces"], "count": 1}
        assert s[1]["pieces"]["dropped"]["count"] == 0


def test_min_piece_volume_zero_keeps_every_piece():
    mesh = mesher.generate(CsgDomain(TWO_BALLS), {"threads": 1, "min_piece_volume": 0})
    s = _by_id(compute_stats(mesh))
    assert s[0]["pieces"]["count"] == 2
    assert s[0]["pieces"]["dropped"] == {"count": 0, "tets": 0, "volume": 0.0}


def _blob_and_speck(n=20):
    """A cube of 10 voxels a side and, apart from it, a speck of 2 by 2 by 1 voxels (one or two
    voxels alone the lattice does not resolve at all)."""
    a = np.zeros((n, n, n), np.uint8)
    a[3:13, 3:13, 3:13] = 1
    a[16, 16:18, 16:18] = 1
    return VoxelDomain(a, rule=InsideRule("threshold", threshold=0.5, phase="above"))


def test_the_default_bound_drops_a_speck_and_option_zero_keeps_it():
    """Default min_piece_volume = h_min^3 = 1 voxel: the speck's piece (0.75 voxel: the
    interpolant's inside set around the four centres) goes, the cube stays; with 0 both stay."""
    kept = mesher.generate(_blob_and_speck(), {"threads": 1, "min_piece_volume": 0})
    pieces = region_pieces(kept)[0]
    assert pieces["count"] == 2 and pieces["smallest_volume"] < 1.0
    mesh = mesher.generate(_blob_and_speck(), {"threads": 1})
    assert mesh.info["resolved_options"]["min_piece_volume"] == 1.0
    assert region_pieces(mesh)[0]["count"] == 1
    check_mesh(_arrays(mesh), box=((0, 0, 0), (20, 20, 20)))
    dropped = _by_id(compute_stats(mesh))[0]["pieces"]["dropped"]
    assert dropped["count"] == 1
    assert dropped["volume"] == pytest.approx(pieces["smallest_volume"], rel=1e-9)
    assert mesh_volume(_arrays(mesh), 0) == pytest.approx(
        mesh_volume(_arrays(kept), 0) - dropped["volume"], rel=1e-9)


def test_min_piece_volume_is_refused_below_zero():
    with pytest.raises(mesher.InputError):
        mesher.generate(CsgDomain(TWO_BALLS), {"min_piece_volume": -1})


def _oriented(faces, patch, region):
    """Each triangle as its nodes rotated to start at the smallest (orientation kept), with its
    patch and region: a set independent of the order of the triangles."""
    f = np.asarray(faces)
    k = np.argmin(f, axis=1)
    rot = np.stack([f[np.arange(len(f)), (k + i) % 3] for i in range(3)], axis=1)
    return set(zip(map(tuple, rot.tolist()), np.asarray(patch).tolist(),
                   np.asarray(region).tolist()))


@pytest.mark.parametrize("material", ["inside", "both"])
def test_the_boundary_after_a_drop_is_the_boundary_of_the_tets_left(material):
    """The boundary triangles updated where the pieces went equal those found again over the
    whole mesh (mesher.pieces.boundary_faces): the same triangles, orientations, patches and
    regions. The input: a porous volume whose mesh has pieces of a few tets."""
    from mesher.pieces import _face_keys, boundary_faces
    from scipy import ndimage

    rng = np.random.default_rng(0)
    f = ndimage.gaussian_filter(rng.standard_normal((20, 20, 20)), sigma=1.0, mode="wrap")
    a = f <= np.quantile(f, 0.3)
    mesh = mesher.generate(VoxelDomain(a), {"threads": 1, "material": material})
    assert sum(d["count"] for d in mesh.info["pieces_dropped"].values()) > 0
    box = (mesh.info["box"]["min"], mesh.info["box"]["max"])
    again = boundary_faces(mesh.points, mesh.tets, mesh.region, box)
    assert _oriented(mesh.faces, mesh.face_patch, mesh.face_region) == _oriented(*again)
    assert len(mesh.faces) == len(again[0])
    check_mesh(_arrays(mesh), box=box)
    # face keys beyond 2^21 node ids: one structured key per triangle, equal for any node order
    big = np.array([[3, 1 << 22, 5], [5, 3, 1 << 22], [1, 2, 3]])
    k = _face_keys(big)
    assert k[0] == k[1] and k[0] != k[2]
