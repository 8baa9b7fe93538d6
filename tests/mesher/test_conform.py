"""Boundary conformity (paper §3.3): shifting, splitting by the cases of Fig. 7 (docs/design.md §2 item 4),
regions, box clipping and patches, on hand-made BCC templates (uniform lattices built here) and
on single tetrahedra cut by a plane."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from mesher import _core, _core_testing
from mesher.domain import CsgDomain

from meshcheck_helpers import (bcc_template, check_mesh, mesh_volume, patch_area, quality_summary,
                               tet_quality, tet_volumes)

UNIT = ([0.0, 0.0, 0.0], [1.0, 1.0, 1.0])


def conform(domain_or_ind, box, a, rotated=False, **opts):
    ind = domain_or_ind.indicator() if hasattr(domain_or_ind, "indicator") else domain_or_ind
    p, t, nb = bcc_template(box[0], box[1], a, rotated=rotated)
    opts.setdefault("smooth_iterations", 0)
    m = _core_testing.conform_template(p, t, nb, ind, list(box[0]), list(box[1]), opts)
    return m, ind


def csg(shape, box=UNIT):
    return CsgDomain({"box": {"min": box[0], "max": box[1]}, "shape": shape})


# --- box clipping --------------------------------------------------------------------------

@pytest.mark.parametrize("rotated", [False, True])
def test_unit_box_inside_the_object_has_volume_one(rotated):
    dom = csg({"sphere": {"center": [0.5, 0.5, 0.5], "radius": 5.0}})
    m, ind = conform(dom, UNIT, 0.1, rotated=rotated)
    check_mesh(m, ind, UNIT)
    assert mesh_volume(m) == pytest.approx(1.0, abs=1e-6)
    # the six box faces, each of area 1, and no interface
    for patch in range(1, 7):
        assert patch_area(m, patch) == pytest.approx(1.0, abs=1e-9)
    assert not np.any(m["face_patch"] == 0)


def test_box_faces_that_are_lattice_planes_need_no_split():
    # aligned lattice whose nodes lie on the box faces: nothing straddles, nothing is split
    box = ([0.0, 0.0, 0.0], [0.8, 0.8, 0.8])
    dom = csg({"sphere": {"center": [0.4, 0.4, 0.4], "radius": 5.0}}, box)
    p, t, nb = bcc_template([0.1, 0.1, 0.1], [0.7, 0.7, 0.7], 0.2)  # node planes every 0.2 from -0.2
    pts = p.copy()
    m = _core_testing.conform_template(pts, t, nb, dom.indicator(), box[0], box[1], {"smooth_iterations": 0})
    check_mesh(m, dom.indicator(), box)
    assert mesh_volume(m) == pytest.approx(0.8 ** 3, abs=1e-12)


@pytest.mark.parametrize("material", ["inside", "outside"])
@pytest.mark.parametrize("r,clear", [(0.3, True), (0.47, False)])
def test_a_material_clear_of_the_box_is_not_clipped_by_its_planes(r, clear, material):
    # A sphere well inside the box: every tet reaching the box is wholly outside it, so the
    # plane clips are skipped (box_clear) and the mesh has no box faces. At r = 0.47 the tets
    # across the faces' centres meet the sphere: the planes clip as usual. "outside" meshes the
    # sphere as the complement of a box larger than the domain minus the sphere.
    sphere = {"sphere": {"center": [0.5, 0.5, 0.5], "radius": r}}
    shape = sphere if material == "inside" else {"difference": [{"box": {"min": [-1] * 3, "max": [2] * 3}}, sphere]}
    m, ind = conform(csg(shape), UNIT, 0.05, material=material, smooth_iterations=2)
    check_mesh(m, ind, UNIT)
    assert m["info"]["box_clear"] == (1.0 if clear else 0.0)
    assert mesh_volume(m) == pytest.approx(4 / 3 * np.pi * r ** 3, rel=1e-2)
    assert patch_area(m, 0) == pytest.approx(4 * np.pi * r ** 2, rel=2e-2)
    assert not np.any(m["face_patch"] > 0)
    assert set(np.unique(m["region"])) == {0 if material == "inside" else 1}


def test_material_both_is_always_clipped_by_the_planes():
    dom = csg({"sphere": {"center": [0.5, 0.5, 0.5], "radius": 0.3}})
    m, ind = conform(dom, UNIT, 0.05, material="both")
    check_mesh(m, ind, UNIT)
    assert m["info"]["box_clear"] == 0.0
    assert mesh_volume(m) == pytest.approx(1.0, abs=1e-9)


# --- the object --------------------------------------------------------------------------

def test_sphere_volume_area_and_quality():
    r = 0.3
    dom = csg({"sphere": {"center": [0.5, 0.5, 0.5], "radius": r}})
    m, ind = conform(dom, UNIT, r / 12, smooth_iterations=4)
    check_mesh(m, ind, UNIT)
    assert mesh_volume(m) == pytest.approx(4 / 3 * np.pi * r ** 3, rel=5e-3)
    assert patch_area(m, 0) == pytest.approx(4 * np.pi * r ** 2, rel=1e-2)
    s = quality_summary(m)
    assert s["mean_q"] >= 0.72
    assert s["min_dihedral"] >= 5.0
    assert m["info"]["nodes_shifted"] > 0 and m["info"]["tets_split"] > 0
    assert set(np.unique(m["region"])) == {0}


def test_torus_volume():
    R, r = 0.3, 0.1
    dom = csg({"torus": {"center": [0.5, 0.5, 0.5], "axis": [0, 0, 1], "major": R, "minor": r}})
    m, ind = conform(dom, UNIT, 0.025)
    check_mesh(m, ind, UNIT)
    assert mesh_volume(m) == pytest.approx(2 * np.pi ** 2 * R * r * r, rel=1e-2)


@pytest.mark.parametrize("smooth", [0, 4])
@pytest.mark.parametrize("shape", ["sphere", "torus"])
def test_interface_nodes_lie_on_the_surface_to_the_root_tolerance(shape, smooth):
    # Crossing points, case-2,2,0 centres and the smoothing's re-projections are zeros of the
    # indicator along a segment, found to a bracket of 2^-20 of its length (segment_root; a
    # sphere's in closed form, below): every node of the interface is that close to the exact
    # surface. The segments are template edges (at most the long edge a) or the smoothing's
    # normal chords (shorter).
    a = 0.025
    c = np.array([0.5, 0.5, 0.5])
    if shape == "sphere":
        R, r = 0.0, 0.3
        spec = {"sphere": {"center": c.tolist(), "radius": r}}
    else:
        R, r = 0.3, 0.1
        spec = {"torus": {"center": c.tolist(), "axis": [0, 0, 1], "major": R, "minor": r}}
    m, ind = conform(csg(spec), UNIT, a, smooth_iterations=smooth)
    nodes = np.unique(m["faces"][m["face_patch"] == 0])
    q = m["points"][nodes] - c
    ring = np.hypot(q[:, 0], q[:, 1]) - R  # in the plane of the torus's core circle (R = 0: the centre)
    dist = np.sqrt(ring ** 2 + q[:, 2] ** 2) - r
    assert len(nodes) > 1000
    assert np.abs(dist).max() <= a * 2.0 ** -20 + 1e-12
    if smooth:
        assert m["info"]["smooth_moves"] > 0


# a pack of 27 spheres on a jittered grid: apart, or every neighbouring pair overlapping
_g = (np.arange(3) + 0.5) / 3
PACK_CENTRES = (np.stack(np.meshgrid(_g, _g, _g, indexing="ij"), -1).reshape(-1, 3)
                + np.random.default_rng(3).uniform(-0.02, 0.02, (27, 3)))


@pytest.mark.parametrize("smooth", [0, 4])
@pytest.mark.parametrize("shape", ["sphere", "pack", "overlapping_pack"])
def test_sphere_zeros_are_in_closed_form(shape, smooth):
    # A program of one sphere or one sphere pack gives its zeros along a segment in closed form
    # (where the segment leaves the sphere that holds its inner end): the interface nodes lie on
    # the spheres to rounding, not to the root tolerance a 2^-20 (about 2.4e-8 here) that the
    # search leaves. Where spheres overlap, an exit inside another sphere is no zero of the union:
    # there the search runs, and the nodes lie within its tolerance.
    a = 0.025
    if shape == "sphere":
        c, r = np.array([[0.5, 0.5, 0.5]]), 0.3
        spec = {"sphere": {"center": c[0].tolist(), "radius": r}}
    else:
        c, r = PACK_CENTRES, (0.13 if shape == "pack" else 0.19)
        spec = {"spheres": {"centers": c.tolist(), "radii": [r] * len(c)}}
    m, ind = conform(csg(spec), UNIT, a, smooth_iterations=smooth)
    check_mesh(m, ind, UNIT)
    nodes = np.unique(m["faces"][m["face_patch"] == 0])
    p = m["points"][nodes]
    dist = (np.linalg.norm(p[:, None, :] - c[None], axis=2) - r).min(axis=1)
    assert len(nodes) > 1000
    if shape == "overlapping_pack":
        gaps = np.linalg.norm(c[:, None] - c[None], axis=2)[np.triu_indices(len(c), 1)]
        assert (gaps < 2 * r).sum() >= 54  # every pair of grid neighbours overlaps
        assert np.abs(dist).max() <= a * 2.0 ** -20 + 1e-12
    else:
        assert np.abs(dist).max() <= 1e-14
    if smooth:
        assert m["info"]["smooth_moves"] > 0


HOLES = {"difference": [
    {"box": {"min": [-1, -1, -1], "max": [2, 2, 2]}},
    {"spheres": {"centers": [[0, 0.5, 0.5], [0.5, 0.5, 0.5], [1, 1, 1]], "radii": [0.25, 0.2, 0.3]}}]}
# half of the sphere on the face x = 0, the whole central one, an eighth of the corner one
HOLES_VOLUME = 1 - 4 / 3 * np.pi * (0.25 ** 3 / 2 + 0.2 ** 3 + 0.3 ** 3 / 8)


@pytest.mark.parametrize("rotated", [False, True])
def test_box_with_holes_touching_the_faces(rotated):
    dom = csg(HOLES)
    m, ind = conform(dom, UNIT, 0.04, rotated=rotated)
    check_mesh(m, ind, UNIT)
    assert mesh_volume(m) == pytest.approx(HOLES_VOLUME, rel=1e-2)
    # the face x = 0 lost the half disc of the sphere of radius 0.25
    assert patch_area(m, 1) == pytest.approx(1 - np.pi * 0.25 ** 2, rel=1e-2)


def test_material_both_fills_the_box_and_shares_the_interface():
    dom = csg(HOLES)
    m, ind = conform(dom, UNIT, 0.04, material="both", smooth_iterations=2)
    check_mesh(m, ind, UNIT)
    v0, v1 = mesh_volume(m, 0), mesh_volume(m, 1)
    assert v0 + v1 == pytest.approx(1.0, abs=1e-6)
    assert v0 == pytest.approx(HOLES_VOLUME, rel=1e-2)
    # interface triangles: once, region 0, and they are faces of tets of both regions
    inter = m["faces"][m["face_patch"] == 0]
    assert np.all(m["face_region"][m["face_patch"] == 0] == 0)
    tets, reg = m["tets"], m["region"]

    def face_set(sel):
        f = tets[sel][:, [[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]]].reshape(-1, 3)
        return {tuple(x) for x in np.sort(f, axis=1)}

    keys = {tuple(x) for x in np.sort(inter, axis=1)}
    assert keys <= face_set(reg == 0) and keys <= face_set(reg == 1)
    # the box patches of both regions together cover each box face
    for patch in range(1, 7):
        assert patch_area(m, patch) == pytest.approx(1.0, abs=1e-9)


def test_material_outside_is_box_minus_object():
    r = 0.3
    dom = csg({"sphere": {"center": [0.5, 0.5, 0.5], "radius": r}})
    m, ind = conform(dom, UNIT, r / 8, material="outside")
    check_mesh(m, ind, UNIT)
    assert set(np.unique(m["region"])) == {1}
    assert mesh_volume(m) == pytest.approx(1 - 4 / 3 * np.pi * r ** 3, rel=1e-3)
    assert patch_area(m, 0) == pytest.approx(4 * np.pi * r ** 2, rel=1e-2)


# --- the splitting cases of Fig. 7 on single tets --------------------------------------------

def _cut_volume(tet_pts, inside):
    """Exact volume of {x in tet : plane value(x) < 0} for a plane given by value = inside(x)."""
    v = np.array([inside(p) for p in tet_pts])
    pts = [p for p, s in zip(tet_pts, v) if s <= 0]
    for i in range(4):
        for j in range(i + 1, 4):
            if v[i] * v[j] < 0:
                t = v[i] / (v[i] - v[j])
                pts.append(tet_pts[i] + t * (tet_pts[j] - tet_pts[i]))
    pts = np.array(pts)
    if len(pts) < 4:
        return 0.0
    try:
        return ConvexHull(pts).volume
    except Exception:  # flat
        return 0.0


def _best_shift_q(p, vol):
    """Best q the tet reaches when one vertex moves to a crossing point with z = 0.5."""
    order = np.array([[0, 1, 2, 3] if vol > 0 else [0, 1, 3, 2]])
    best = 0.0
    for i in range(4):
        for j in range(4):
            if (p[i, 2] - 0.5) * (p[j, 2] - 0.5) < 0:
                t = (0.5 - p[i, 2]) / (p[j, 2] - p[i, 2])
                moved = p.copy()
                moved[i] = p[i] + t * (p[j] - p[i])
                best = max(best, tet_quality(moved, order)[0])
    return best


@pytest.mark.parametrize("heights,case", [
    ((-1, 1, 1, 1), "1,3,0"), ((-1, -1, -1, 1), "3,1,0"), ((-1, -1, 1, 1), "2,2,0"),
    ((-1, 1, 1, 0), "1,2,1"), ((-1, -1, 1, 0), "2,1,1"), ((-1, 1, 0, 0), "1,1,2")])
def test_splitting_cases_on_single_tets(heights, case):
    """Many random tets whose vertices have the given signs for the plane z = 0.5 (0 = exactly on
    it): the inside and outside parts have the exact volumes and counts of the case."""
    rng = np.random.default_rng(7)
    pts, tets = [], []
    for k in range(60):
        while True:
            xy = rng.uniform(0.1, 0.9, (4, 2))
            z = np.array([0.5 + h * rng.uniform(0.05, 0.35) if h else 0.5 for h in heights])
            p = np.column_stack([xy, z])
            vol = np.dot(np.cross(p[1] - p[0], p[2] - p[0]), p[3] - p[0]) / 6
            # pass 1 shifts nothing: no shift reaches half of the limit below (0.445), down to
            # which a shift is still taken when the split would be worse
            if abs(vol) > 2e-3 and _best_shift_q(p, vol) < 0.44:
                break
        order = [0, 1, 2, 3] if vol > 0 else [0, 1, 3, 2]
        tets.append([4 * k + i for i in order])
        pts.extend(p)
    pts, tets = np.array(pts), np.array(tets, np.int32)
    box = ([0.0, 0.0, 0.0], [1.0, 1.0, 1.0])
    plane = _core_testing.PlaneIndicator([0.5, 0.5, 0.5], [0, 0, 1])
    # with a quality limit of 0.89 for shifts nothing shifts: every tet is split
    m = _core_testing.conform_template(pts, tets, np.zeros(len(pts), np.uint8), plane, box[0], box[1],
                                {"material": "both", "smooth_iterations": 0, "shift_quality": 0.89})
    # (isolated tets: their outer faces are no boundary of the box, so no full check_mesh)
    assert np.all(tet_volumes(m["points"], m["tets"]) > 0)
    inter = np.unique(m["faces"][m["face_patch"] == 0])
    assert np.allclose(m["points"][inter, 2], 0.5, atol=1e-6)
    assert len(m["faces"]) == {"1,3,0": 60, "3,1,0": 60, "2,2,0": 240, "1,2,1": 60, "2,1,1": 60,
                               "1,1,2": 60}[case]
    vin = sum(_cut_volume(pts[t], lambda x: x[2] - 0.5) for t in tets)
    vall = tet_volumes(pts, tets).sum()
    assert mesh_volume(m, 0) == pytest.approx(vin, rel=1e-5)
    assert mesh_volume(m, 0) + mesh_volume(m, 1) == pytest.approx(vall, rel=1e-12)
    n_in, n_out = np.bincount(m["region"], minlength=2)
    info = m["info"]
    assert info["nodes_shifted"] == 0
    steiner = info["steiner_points"]
    expect = {"1,3,0": (60, 180 + 5 * steiner), "3,1,0": (180 + 5 * steiner, 60), "2,2,0": (360, 360),
              "1,2,1": (60, 120), "2,1,1": (120, 60), "1,1,2": (60, 60)}[case]
    assert (n_in, n_out) == expect
    if case == "2,2,0":
        assert info["centre_points"] == 60


def test_wedge_with_cyclic_diagonals_gets_a_steiner_point():
    # the shorter diagonals of the three quads of this wedge form a cycle: no 3-tet split exists
    I = [0.5751084860760564, 0.42543788194391663, 0.2074776944128006]
    O = [[0.01625971012975136, 0.7684094251077606, 0.5913411164231237],
         [0.905795103060842, 0.6593803573497996, 0.8268890690320194],
         [0.5630147567025565, 0.8920545605360195, 0.8313665469181224]]
    p = np.array([I] + O)
    t = np.array([[0, 1, 2, 3]], np.int32)
    if np.dot(np.cross(p[1] - p[0], p[2] - p[0]), p[3] - p[0]) < 0:
        t = t[:, [0, 1, 3, 2]]
    plane = _core_testing.PlaneIndicator([0.5, 0.5, 0.5], [0, 0, 1])
    m = _core_testing.conform_template(p, t, np.zeros(4, np.uint8), plane, [0, 0, 0], [1, 1, 1],
                                {"material": "both", "smooth_iterations": 0, "shift_quality": 0.89})
    assert m["info"]["steiner_points"] == 1
    assert np.bincount(m["region"]).tolist() == [1, 8]
    assert np.all(tet_volumes(m["points"], m["tets"]) > 0)
    assert mesh_volume(m, 0) + mesh_volume(m, 1) == pytest.approx(tet_volumes(p, t)[0], rel=1e-12)
    assert mesh_volume(m, 0) == pytest.approx(_cut_volume(p, lambda x: x[2] - 0.5), rel=1e-5)


def test_crossing_point_on_a_vertex_makes_it_nio():
    # a vertex 1e-9 below the plane: it is forced onto the surface, no sliver is made
    p = np.array([[0.2, 0.2, 0.5 - 1e-9], [0.8, 0.3, 0.8], [0.3, 0.8, 0.8], [0.5, 0.5, 0.95]])
    t = np.array([[0, 1, 2, 3]], np.int32)
    if np.dot(np.cross(p[1] - p[0], p[2] - p[0]), p[3] - p[0]) < 0:
        t = t[:, [0, 1, 3, 2]]
    plane = _core_testing.PlaneIndicator([0.5, 0.5, 0.5], [0, 0, 1])
    m = _core_testing.conform_template(p, t, np.zeros(4, np.uint8), plane, [0, 0, 0], [1, 1, 1],
                                {"material": "both", "smooth_iterations": 0, "shift_quality": 0.89})
    assert m["info"]["nodes_forced"] == 1
    assert len(m["tets"]) == 1 and m["region"][0] == 1  # the whole tet is outside, one face on z = 0.5
    assert np.all(tet_volumes(m["points"], m["tets"]) > 0)


def test_bad_template_is_refused():
    p, t, nb = bcc_template([0, 0, 0], [1, 1, 1], 0.5)
    t = t.copy()
    t[0, 0] = len(p) + 5
    with pytest.raises(ValueError, match="out of range"):
        _core_testing.conform_template(p, t, nb, _core_testing.SpheresIndicator([0.5, 0.5, 0.5], [0.3]), [0, 0, 0], [1, 1, 1], {})


# --- pinches of the surface --------------------------------------------------------------

def packed_blob_16(hexbits):
    """A 16^3 blob crop packed as bits in C order (pore = 1), as a voxel domain with its box."""
    from mesher.domain import InsideRule, VoxelDomain

    bits = np.unpackbits(np.frombuffer(bytes.fromhex(hexbits), np.uint8))
    a = np.ascontiguousarray(bits.reshape(16, 16, 16))
    dom = VoxelDomain(a, (1.0, 1.0, 1.0), (0.0, 0.0, 0.0), InsideRule("threshold", threshold=0.5, phase="above"))
    lo, hi = dom.box
    return dom, lo, hi


def packed_blob_16_meshes(hexbits, threads):
    """That crop meshed at 2 voxels at the surface, before smoothing and with the default
    smoothing, each checked as a valid mesh."""
    dom, lo, hi = packed_blob_16(hexbits)
    opts = {"h_min": 2.0, "h_surface": 2.0, "h_max": 8.0, "threads": threads}
    meshes = []
    for o in (dict(opts, smooth_iterations=0), opts):
        m = _core.generate(dom.indicator(), list(lo), list(hi), o, None)
        check_mesh(m, dom.indicator(), (lo, hi))
        meshes.append(m)
    return meshes


# A 16^3 crop ([112:128, 32:48, 48:64] in z, y, x) of the bench's periodic blob volume
# (bench.cases.blob_volume(136, seed=0), pore = 1), bits packed in C order. Meshed at 2 voxels
# at the surface it has three pinched edges; the midpoint of one lies on a saddle line of the
# indicator, where a split node used to land on the surface and leave two pinched half-edges
# (the repair then doubled its edges every round and gave up with the surface pinched).
PINCH_BLOB_16 = (
    "fffffffefffeffffffffffffffff3fff0fff0fff0fff1fff3ffffffffffffff7fffefffcfffcfffcffffffffffffffff"
    "3fff1fff1fff1fff3fff7ffffffffffffff8fff8fff8fffcfffeffffffffffffffff7fff3fff3fff3fffffffffffffff"
    "fff0fff0fff8fffcfffeffffffffffffffffffffffffffffffffffffffffffffffe0ffe0fff0fffcffffffffffffffff"
    "ffffffffffffffffffffffffffffffffffc0ffc0ffe0fff8ffffffffffffffffffffffffffffffffffffc7ff87ff8fff"
    "ff80ff80ff80ffe0ffffffffffffffffffffffffffffffffefffc3ff83ff03ffff00ff00ff00ff83ffffffffffffffff"
    "fffffffffffefffee7fec3fe83ff03ffff00fe00fe00ff03ffdffffffffffffffffffffffffefffcfffcc3fe81fe01ff"
    "ff00fe00fe01ff03ff8ffffffffffffffffffffefffcfffcfff8e3fcc1fc81ffff80ff00ff01ff03ff8fffffffffffff"
    "fffffffefff8fff8fff0fff8e1fcc0ffbfc0ff81ff83ff07ff0fffbffffffffffffffe7efff0ffe0ffe0ffe0f0f0c07e"
    "0ff10ff10fe70fff073f003f003f003f003f001e7000fc00fc00fc00f000e0020fff0fff07ff03ff00ff003f003f003f"
    "003f001e00007800fc00f800f800e00107ff07ff07ff03ff00ff007f003f003f003f001f00003000f800f800f800e001"
    "03fc03fe03ff03ff01ff007f007f003f003f003f001f10007800f800f800f000"
)


@pytest.mark.parametrize("threads", [1, 2])
def test_pinch_on_a_saddle_line_is_undone(threads):
    dom, lo, hi = packed_blob_16(PINCH_BLOB_16)
    m = _core.generate(dom.indicator(), list(lo), list(hi),
                       {"h_min": 2.0, "h_surface": 2.0, "h_max": 8.0, "smooth_iterations": 0,
                         "threads": threads}, None)
    assert m["info"]["pinches_split"] >= 2 and m["info"]["pinches_left"] == 0
    # valid tets, every face in at most two tets, every boundary edge in exactly two triangles
    check_mesh(m, dom.indicator(), (lo, hi))


# A 16^3 crop ([108:124, 156:172, 52:68] in z, y, x) of bench.cases.blob_volume(200, seed=0)
# (pore = 1), bits packed in C order. Meshed at 2 voxels at the surface it has three pinched
# edges. The midpoint of one lies just off the surface, not on it: the split node there is pinned,
# so the clip cannot shift it onto the crossing points that fall 0.002 voxels from it on its new
# edges, and it used to split the tets around it into slivers that thin (q below 0.002 after
# smoothing). Such a node is now placed off the edge, clear of the surface.
PINCH_NEAR_SURFACE_16 = (
    "03ff01ff80ffc0ffe07fffc0ff80ff80ff00ff00fe00fc00f800f0000000000007ff01ff80ff807fc0fffffffff8fff0"
    "ffc0ff00fe00f800f000c00000000000ffff80ff807fc07fc0fffffffffffffcfff0ff80fc00f800e000000000000000"
    "fffff03fc03fc03fe07ffffffffffffffff8ffc0fc00f0000000000000000000ff07fc0ff80ff00ff81fffffffffffff"
    "ffffffe0fc0000000000000000000000ff01fe03fc07fc07fc07ff0fffffffffffffffcffe0100000000000000000000"
    "ff00fe01fe03fc03fe03ff03ff83ffc7ffefffcfff0f00070003000300030007ff00ff01fe01fe01fe01ff03ff03ff87"
    "ffcfffdfff9f201f000f000f001f003fff80ff00fe01fe01fe01ff01ff03ff87ff9fffffffff7e3f003f003f007f00ff"
    "ffc0ff80ff01ff01ff01ff03ff07ff8fffffffffffff7fff007f007f00ff00ffffe1ffc1ff81ff01ff03ff07ff9fffff"
    "ffffffffffff7fff007f007f00ff01ffffffffe1ffc1ff81ff03ff1ffffffffffffffffffe7f7c7f007f007f00ff01ff"
    "ffffffe3ff81ff01fe07ff3fff7fff7ffe7ffe7f7c3f383f003f003f007f01fffffffe01fc01fc01fc07fe1ffe3ffe3f"
    "fc3ffc3f783f781f381f101f083f1e7ffe07fc01fc00fc01fc03fc07fc1ffc1ffc1ff81f781f781f781f781ffc1ffe3f"
    "fc03fc00f800f800f801fc03fc0ffc0ff81ff81ff80ff80ff80ff80ffc1ffc1f"
)


@pytest.mark.parametrize("threads", [1, 2])
def test_a_pinch_split_node_near_the_surface_leaves_no_slivers(threads):
    raw, smoothed = packed_blob_16_meshes(PINCH_NEAR_SURFACE_16, threads)
    assert raw["info"]["pinches_split"] >= 1 and raw["info"]["pinches_left"] == 0
    # before smoothing: no edge shorter than 1/40 of the surface edge (0.0017 voxels before)
    t = raw["tets"]
    edges = np.concatenate([t[:, [i, j]] for i in range(4) for j in range(i + 1, 4)])
    assert np.linalg.norm(raw["points"][edges[:, 0]] - raw["points"][edges[:, 1]], axis=1).min() >= 0.05
    # after the default smoothing: no sliver (min q 0.0015 before, 0.116 now)
    assert quality_summary(smoothed)["min_q"] >= 0.05


# A 16^3 crop ([144:160, 84:100, 28:44] in z, y, x) of bench.cases.blob_volume(160, seed=0)
# (pore = 1) at the box face z = 160, bits packed in C order. Meshed at 2 voxels at the surface,
# the surface crosses two face edges a fifth of an edge from the face node (6, 8, 16). Shifting
# the node there leaves its tets at q 0.17, below shift_quality (0.2); splitting instead made a
# face triangle with a 156 degree angle and a tet of q 0.0004 (0.0063 after smoothing). Such a
# shift is now taken when the split would be more than twice as bad.
SHIFT_OVER_SPLIT_16 = (
    "ffffffffffffffffffffc3ff03ff01ff01ff01ff00ff00ff00ff00ff80fff3ffffffffffffffffffffffe3ff03ff01ff"
    "01ff01ff01ff00ff00ff00ff80fff3ffffffffffffffffffffffe3ff03ff03ff01ff01ff01ff01ff00ff00ff00fff3ff"
    "f3ffffffffffffffffffe3ff83ff03ff03ff03ff03ff01ff01ff01ff01ffffffe1fff1fffbffffffffffe7ff87ff07ff"
    "07ff07ff03ff03ff03ff03ff07ffffff01ffe1fff3ffffffffffffff07ff07ff07ff07ff07ff07ff07ff07ff0fffffff"
    "01ff03ff77ff7fff7fff1fff0fff07ff07ff07ff07ff0fff0fff0fff1fffffff03ff07ff1fff1fff1fff0fff07ff07ff"
    "07ff07ff07ff0fff0fff0fff1fffffcf1fff1fff1fff1fff0fff07ff07ff07ff07ff07ff07ff0fff0fff1fff3fcfff87"
    "7fff1fff1fff0fff0fff07ff03ff03ff03ff03ff07ff07ff0fff1fffff87ff03ffff3fff1fff0fff07ff07ff03ff01ff"
    "01ff01ff03ff07ff0fff1fcfff87ff03ffff3fff1fff0fff07ff03ff01ff00ff00ff00ff01ff07ff0fff1f8fff03ff03"
    "ffff7fff1fff0fff07ff03ff01ff00ff007f007f00ff07ff1fdfbf87ff03fe03ffffffff3fff1fff07ff03ff00ff007f"
    "007f003f03ff0fff1fdfff87ff07fe03ffffffff7fff3fff1fff03ff00ff007f007f063f0fff1fff3fcfff87ff07fe03"
    "ffffffffffffffff7fff7fff3dff1cff1fff1fff1fff1fcf3f87ff87ff03fe03"
)


@pytest.mark.parametrize("threads", [1, 2])
def test_a_shift_below_the_limit_is_taken_where_the_split_would_make_a_sliver(threads):
    raw, smoothed = packed_blob_16_meshes(SHIFT_OVER_SPLIT_16, threads)
    assert raw["info"]["nodes_shifted_over_split"] >= 1
    # before smoothing: min q 0.0004 before, 0.045 now
    assert quality_summary(raw)["min_q"] >= 0.02
    # after the default smoothing: min q 0.0063 before, 0.18 now
    assert quality_summary(smoothed)["min_q"] >= 0.1
