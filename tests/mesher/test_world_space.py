"""A volume's orientation (docs/inputs.md, "World (scanner) space"): the mesh is made in voxel
space and its nodes mapped into the file's world space by the header's rotation and flips
(NIfTI affine, NRRD space directions, MetaImage TransformMatrix); ``space voxel`` keeps the
array's axes.

The real MRI volumes of tests/data/mri carry a flipped x axis (anatomical.nii) and an oblique,
anisotropic affine (aniso_vox.nii.gz). The independent oracle is nibabel's ``apply_affine`` (for
NRRD and MetaImage, the sum over the axes that their headers define): each node of the world
mesh must be where it puts the voxel index the same node has in the voxel-space mesh."""
from __future__ import annotations

import nibabel as nib
import nrrd
import numpy as np
import pytest
from nibabel.affines import apply_affine

from mesher import InputError, compute_stats, generate
from mesher.io import load_domain, read_volume
from meshcheck_helpers import check_mesh, tet_volumes

BOX_PATCHES = {1: (0, "min"), 2: (0, "max"), 3: (1, "min"), 4: (1, "max"), 5: (2, "min"), 6: (2, "max")}


def pair(path, options, mesh_options):
    """The same input meshed in voxel space and in world space, with their domains."""
    dv = load_domain(path, {**options, "space": "voxel"})
    dw = load_domain(path, options)
    return dv, generate(dv, mesh_options), dw, generate(dw, mesh_options)


def index_of(points, dv):
    """Continuous voxel index (x, y, z) of voxel-space points: index 0 at the first voxel's
    centre."""
    return (points - (np.asarray(dv.origin) + 0.5 * np.asarray(dv.spacing))) / np.asarray(dv.spacing)


def signed_boundary_volume(m):
    """Divergence theorem over the boundary triangles as listed (outward: positive)."""
    p = m.points[m.faces]
    return float(np.einsum("ij,ij->i", p[:, 0], np.cross(p[:, 1], p[:, 2])).sum() / 6.0)


def check_world_mesh(mv, mw, world_of_index, dv, det):
    """The properties every world mesh must have against its voxel-space twin."""
    # the same tets, two nodes swapped where the map flips
    expected_tets = mv.tets[:, [0, 2, 1, 3]] if det < 0 else mv.tets
    np.testing.assert_array_equal(mw.tets, expected_tets)
    np.testing.assert_array_equal(mw.region, mv.region)
    # every node where the header puts its voxel index
    scale = float(np.abs(mw.points).max())
    np.testing.assert_allclose(mw.points, world_of_index(index_of(mv.points, dv)), rtol=0,
                               atol=1e-9 * scale)
    # valid, positively oriented, faces outward (check_mesh asserts all three)
    check_mesh(mw.__dict__)
    assert tet_volumes(mw.points, mw.tets).min() > 0
    # volumes: voxel space's times |det|, region by region
    for r in np.unique(mw.region):
        vv = tet_volumes(mv.points, mv.tets[mv.region == r]).sum()
        vw = tet_volumes(mw.points, mw.tets[mw.region == r]).sum()
        assert vw == pytest.approx(vv * abs(det), rel=1e-9)
    if len(np.unique(mw.region)) == 1:  # the boundary as listed encloses +volume: outward
        assert signed_boundary_volume(mw) == pytest.approx(vw, rel=1e-9)
    # every box-face patch lies on the world image of its voxel-space plane
    lo, hi = (np.asarray(c, float) for c in mv.info["box"].values())
    for pid, (axis, end) in BOX_PATCHES.items():
        nodes = np.unique(mw.faces[mw.face_patch == pid])
        if not len(nodes):
            continue
        plane_index = index_of((lo if end == "min" else hi)[None, :], dv)[0][axis]
        # three world points of the plane: index on that axis fixed, the other two free
        base = np.zeros((3, 3))
        base[:, axis] = plane_index
        base[1, (axis + 1) % 3] += 1.0
        base[2, (axis + 2) % 3] += 1.0
        a, b, c = world_of_index(base)
        normal = np.cross(b - a, c - a)
        normal /= np.linalg.norm(normal)
        dist = (mw.points[nodes] - a) @ normal
        assert np.abs(dist).max() < 1e-9 * scale, (pid, np.abs(dist).max())
        # and in voxel space the same nodes are on the axis-aligned plane
        assert np.all(mv.points[nodes, axis] == (lo if end == "min" else hi)[axis])


@pytest.mark.parametrize("name,material", [("anatomical.nii", "both"), ("aniso_vox.nii.gz", "inside")])
def test_nifti_nodes_are_the_affine_of_their_voxel_index(mri_dir, name, material):
    path = mri_dir / name
    img = nib.load(str(path))
    dv, mv, dw, mw = pair(path, {"threshold": "otsu", "phase": "above"},
                          {"material": material, "h_min": 2 * 4.0, "h_max": 8 * 4.0,
                           "smooth_iterations": 1})
    affine = img.affine
    det = float(np.linalg.det(affine[:3, :3] / np.linalg.norm(affine[:3, :3], axis=0)))
    assert dw.world is not None and dw.world.det == pytest.approx(det, abs=1e-6)
    check_world_mesh(mv, mw, lambda ijk: apply_affine(affine, ijk), dv, det)
    # the voxel-space mesh is the one of the array's axes, untouched
    assert "world" not in mv.info and dv.info["world_not_applied"]
    lo, hi = (np.asarray(c) for c in mv.info["box"].values())
    assert np.all(mv.points >= lo) and np.all(mv.points <= hi)
    # the statistics: the same volumes and fractions, the map recorded
    sv, sw = compute_stats(mv), compute_stats(mw)
    assert sw["volume"] == pytest.approx(sv["volume"], rel=1e-9)
    assert sw["volume_fraction"] == pytest.approx(sv["volume_fraction"], rel=1e-9)
    assert sw["preprocessing"]["world"]["det"] == pytest.approx(det, abs=1e-6)
    assert sw["validity"] == {"inverted": 0, "zero_volume": 0}
    # a rotation or flip keeps every shape: the same qualities and angles
    assert sw["quality"]["mean"] == pytest.approx(sv["quality"]["mean"], rel=1e-9)
    assert sw["dihedral_deg"]["min"] == pytest.approx(sv["dihedral_deg"]["min"], rel=1e-6)
    if material == "both":  # the whole box: its voxel count times the voxel volume
        nz, ny, nx = dv.array.shape
        assert sw["volume"] == pytest.approx(nx * ny * nz * np.prod(dv.spacing), rel=1e-9)


def test_anatomical_flip_puts_the_mesh_where_the_scanner_sees_it(mri_dir):
    # x flipped: in voxel space x grows with the index, in the scanner it falls from x = 32 mm
    path = mri_dir / "anatomical.nii"
    v = read_volume(path, {})
    assert v.info["world"]["direction"] == [[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    assert v.info["world"]["pivot"] == [32.0, -40.0, -16.0]  # the first voxel's centre
    d = load_domain(path, {"threshold": "otsu", "phase": "above"})
    m = generate(d, {"material": "both", "h_min": 8.0, "h_max": 16.0, "smooth_iterations": 0})
    nx = d.array.shape[2]
    assert m.points[:, 0].max() == pytest.approx(32.0 + 1.0)          # the first voxel's face
    assert m.points[:, 0].min() == pytest.approx(32.0 + 1.0 - 2.0 * nx)  # the last one's


def write_mha(path, a, spacing, offset, matrix):
    """A MetaImage file by hand: TransformMatrix lists the world direction of x, then y, z."""
    head = ["ObjectType = Image", "NDims = 3", "BinaryData = True",
            "BinaryDataByteOrderMSB = False", "CompressedData = False",
            "TransformMatrix = " + " ".join(repr(float(v)) for v in np.ravel(matrix)),
            "Offset = " + " ".join(repr(float(v)) for v in offset),
            "ElementSpacing = " + " ".join(repr(float(v)) for v in spacing),
            "DimSize = " + " ".join(str(n) for n in a.shape[::-1]),
            "ElementType = MET_UCHAR", "ElementDataFile = LOCAL"]
    path.write_bytes(("\n".join(head) + "\n").encode() + np.ascontiguousarray(a, np.uint8).tobytes())


def ball(shape=(10, 12, 14)):
    z, y, x = np.meshgrid(*(np.arange(n) + 0.5 for n in shape), indexing="ij")
    c = np.array(shape[::-1]) / 2.0
    return ((x - c[0]) ** 2 + (y - c[1]) ** 2 + (z - c[2]) ** 2 <= 16).astype(np.uint8) * 200


MESH = {"material": "both", "h_min": 1.0, "h_max": 4.0, "smooth_iterations": 1}


def rotation(axis, deg):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    t = np.radians(deg)
    return np.eye(3) + np.sin(t) * k + (1 - np.cos(t)) * k @ k


def test_nrrd_space_directions(tmp_path):
    a = ball()
    spacing = np.array([0.5, 0.75, 1.25])
    r = rotation([1, 2, 3], 40) @ np.diag([1, 1, -1])  # oblique and a flip
    directions = (r * spacing).T  # row a: the world vector of one step along array axis a
    origin = np.array([10.0, -20.0, 5.0])
    path = tmp_path / "oblique.nrrd"
    nrrd.write(str(path), a, {"space": "left-posterior-superior", "space directions": directions,
                              "space origin": origin, "encoding": "raw"}, index_order="C")
    dv, mv, dw, mw = pair(path, {"threshold": 100, "phase": "above"}, MESH)
    assert dw.info["space"] == "left-posterior-superior"
    np.testing.assert_allclose(dv.spacing, spacing, rtol=1e-12)
    check_world_mesh(mv, mw, lambda ijk: origin + ijk @ directions, dv, -1.0)


@pytest.mark.parametrize("matrix,det", [
    ([[0, 1, 0], [-1, 0, 0], [0, 0, -1]], -1.0),   # axes permuted and z flipped
    ([[0, 2, 0], [-1, 0, 0], [0, 0, 1]], 2.0),     # a header that also scales x: volumes x 2
])
def test_metaimage_transform_matrix(tmp_path, matrix, det):
    a = ball()
    spacing, offset = np.array([0.5, 1.0, 0.8]), np.array([-3.0, 4.0, 100.0])
    path = tmp_path / "turned.mha"
    write_mha(path, a, spacing, offset, matrix)
    m = np.asarray(matrix, float)
    dv, mv, dw, mw = pair(path, {"threshold": 100, "phase": "above"}, MESH)
    # ITK: world = offset + sum over axes a of index_a * spacing_a * (TransformMatrix row a)
    check_world_mesh(mv, mw, lambda ijk: offset + (ijk * spacing) @ m, dv, det)
    s = compute_stats(mw)
    nz, ny, nx = a.shape
    box = nx * ny * nz * float(np.prod(spacing))
    assert s["volume"] == pytest.approx(box * abs(det), rel=1e-9)
    assert s["box_volume"] == pytest.approx(box * abs(det), rel=1e-12)
    assert s["volume_fraction"] == pytest.approx(1.0, rel=1e-9)
    if det == -1.0:  # a permutation keeps the box faces axis-aligned: xmin is now at y = max
        nodes = np.unique(mw.faces[mw.face_patch == 1])
        assert np.allclose(mw.points[nodes, 1], offset[1] - 0.5 * spacing[0])


def test_identity_and_voxel_space_leave_the_nodes(tmp_path):
    a = ball()
    path = tmp_path / "plain.mha"
    write_mha(path, a, (1, 1, 1), (0.5, 0.5, 0.5), np.eye(3))
    d = load_domain(path, {"threshold": 100, "phase": "above"})
    assert d.world is None and "world" not in d.info
    m = generate(d, MESH)
    assert "world" not in m.info and m.points.min() == 0.0


def test_singular_orientation_is_refused(tmp_path):
    path = tmp_path / "flat.mha"
    write_mha(path, ball(), (1, 1, 1), (0, 0, 0), [[1, 0, 0], [1, 0, 0], [0, 0, 1]])
    with pytest.raises(InputError) as e:
        read_volume(path, {"threshold": 100, "phase": "above"})
    assert e.value.field == "space" and "space voxel" in str(e.value)
    assert read_volume(path, {"space": "voxel"}).info["world_not_applied"]


def test_a_crop_stays_where_it_was_in_the_scanner(mri_dir):
    # the map turns about the whole volume's first voxel, so a crop's nodes are still the
    # affine of their index in the file
    path = mri_dir / "aniso_vox.nii.gz"
    affine = nib.load(str(path)).affine
    crop = (4, 20, 10, 50, 8, 40)  # z0 z1 y0 y1 x0 x1
    dv, mv, dw, mw = pair(path, {"threshold": "otsu", "phase": "above", "crop": crop},
                          {"material": "both", "h_min": 8.0, "h_max": 32.0, "smooth_iterations": 0})
    offset = np.array([crop[4], crop[2], crop[0]], float)  # the crop's first voxel, (x, y, z)
    expected = apply_affine(affine, index_of(mv.points, dv) + offset)
    np.testing.assert_allclose(mw.points, expected, rtol=0, atol=1e-9 * np.abs(expected).max())
    check_mesh(mw.__dict__)
