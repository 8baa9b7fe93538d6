"""Labelled volumes (docs/labels.md): every label a region, conforming to every interface.

The checks of every mesh here: no inverted or zero-volume tet; every face of a tet in at most
two tets; a face in one tet lies on a box plane (every label kept) or is a face of the region
against a label that is not kept; a face in two tets of different labels is an interface
triangle of the mesh (``face_patch`` of that pair, written once, outward for the lower label)
and every interface triangle is such a face; the regions fill the box (volumes add up to it);
every region's volume against the voxel volume of its label."""
import json
from pathlib import Path

import numpy as np
import pytest

from mesher.api import generate
from mesher.errors import InputError
from mesher.labels import FIRST_PAIR_PATCH, LabelDomain, label_stats, tet_dihedral_range, tet_volumes

DATA = Path(__file__).resolve().parents[1] / "data" / "labels"


def nested(n: int = 32) -> np.ndarray:
    """Three labels: a sphere (9) inside a cylinder (5) inside the box (0), rasterised at n^3."""
    z, y, x = np.mgrid[0:n, 0:n, 0:n] + 0.5
    c = n / 2
    lab = np.zeros((n, n, n), np.int32)
    lab[(x - c) ** 2 + (y - c) ** 2 < (0.35 * n) ** 2] = 5
    lab[(x - c) ** 2 + (y - c) ** 2 + (z - c) ** 2 < (0.22 * n) ** 2] = 9
    return lab


def thin_labels(n: int = 32) -> np.ndarray:
    """Six labels, two of them thin: a sheet one voxel thick (label 3), a plate two voxels
    thick (label 4), a sphere (7), a bar (11), a block (-1), the rest 0."""
    z, y, x = np.mgrid[0:n, 0:n, 0:n] + 0.5
    lab = np.zeros((n, n, n), np.int32)
    lab[:, :, : n // 4] = -1
    lab[(x - 20) ** 2 + (y - 16) ** 2 + (z - 16) ** 2 < 36] = 7
    lab[4:10, 22:28, :] = 11
    lab[12, :, :] = 3          # one voxel thick, through the whole box
    lab[:, 6:8, n // 4:] = 4   # two voxels thick
    return lab


def face_table(tets: np.ndarray):
    """Every tet face (sorted node triple) with its tet, and how often each occurs."""
    F = np.concatenate([tets[:, [1, 2, 3]], tets[:, [0, 3, 2]], tets[:, [0, 1, 3]], tets[:, [0, 2, 1]]])
    owner = np.tile(np.arange(len(tets)), 4)
    key = np.sort(F, axis=1)
    uniq, inv, count = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    return uniq, inv.reshape(-1), count, owner


def check_labelled(mesh, domain: LabelDomain, all_kept: bool = True) -> dict:
    r = check_conforming_faces(mesh, domain.box, all_kept)
    stats = label_stats(mesh)
    mean_q = sum(r["quality"]["mean"] * r["n_tets"] for r in stats["regions"].values() if r["n_tets"]) / len(mesh.tets)
    return {"min_dihedral": float(tet_dihedral_range(mesh.points, mesh.tets)[:, 0].min()), "mean_q": float(mean_q),
            "regions": stats["regions"], "patches": stats["patches"]}


def check_conforming_faces(mesh, box, all_kept: bool = True) -> dict:
    """The face-by-face checks of the module's docstring (box: (lo, hi))."""
    P, T = mesh.points, mesh.tets
    vol = tet_volumes(P, T)
    assert vol.min() > 0, "an inverted or zero-volume tet"
    uniq, inv, count, owner = face_table(T)
    assert count.max() <= 2, "a face in more than two tets"
    # faces in one tet: on a box plane (or, when labels are dropped, against one of them)
    lo, hi = (np.asarray(b, float) for b in box)
    single = np.flatnonzero(count == 1)
    X = P[uniq[single]]
    on_plane = np.zeros(len(single), bool)
    for ax in range(3):
        for v in (lo[ax], hi[ax]):
            on_plane |= np.all(X[:, :, ax] == v, axis=1)
    if all_kept:
        assert on_plane.all(), f"{(~on_plane).sum()} faces in one tet off the box: a hole in the mesh"
    # faces in two tets of different labels = the interface triangles, once each
    rows = np.flatnonzero(count[inv] == 2)
    rows = rows[np.argsort(inv[rows], kind="stable")].reshape(-1, 2)
    t0, t1 = owner[rows[:, 0]], owner[rows[:, 1]]
    differ = mesh.region[t0] != mesh.region[t1]
    iface_keys = {tuple(k) for k in uniq[inv[rows[differ, 0]]].tolist()}
    # (faces against a label not kept bound the kept one: faces of one tet, checked below)
    inter = (mesh.face_patch >= FIRST_PAIR_PATCH) & np.isin(mesh.face_other, list(mesh.region_names))
    mesh_keys = [tuple(k) for k in np.sort(mesh.faces[inter], axis=1).tolist()]
    assert len(mesh_keys) == len(set(mesh_keys)), "an interface triangle written twice"
    assert set(mesh_keys) == iface_keys, "interface triangles differ from the faces between labels"
    if not all_kept:  # a face against a dropped label: one tet of its face_region, outward
        against = (mesh.face_patch >= FIRST_PAIR_PATCH) & ~inter
        keys = np.sort(mesh.faces[against], axis=1).tolist()
        single = np.flatnonzero(count[inv] == 1)
        owner_of = dict(zip(map(tuple, uniq[inv[single]].tolist()), owner[single].tolist()))
        tet = np.array([owner_of[tuple(k)] for k in keys])  # (a KeyError: not a face of one tet)
        assert not np.isin(mesh.face_other[against], list(mesh.region_names)).any()
        assert np.all(mesh.region[tet] == mesh.face_region[against])
        Fa = mesh.faces[against]
        na = np.cross(P[Fa[:, 1]] - P[Fa[:, 0]], P[Fa[:, 2]] - P[Fa[:, 0]])
        assert np.all(np.einsum("ij,ij->i", P[T[tet]].mean(axis=1) - P[Fa[:, 0]], na) < 0)
    # each interface triangle bounds its lower label, outward: the lower label's tet lies behind it
    assert np.all(mesh.face_other[inter] > mesh.face_region[inter])
    F = mesh.faces[inter]
    normal = np.cross(P[F[:, 1]] - P[F[:, 0]], P[F[:, 2]] - P[F[:, 0]])
    lower_tet = {}
    for a, b in zip(t0[differ].tolist(), t1[differ].tolist()):
        low = a if mesh.region[a] < mesh.region[b] else b
        lower_tet[tuple(sorted(set(T[a]) & set(T[b])))] = low
    low = np.array([lower_tet[k] for k in mesh_keys])
    assert np.all(mesh.region[low] == mesh.face_region[inter])
    behind = np.einsum("ij,ij->i", P[T[low]].mean(axis=1) - P[F[:, 0]], normal)
    assert np.all(behind < 0), "an interface triangle not outward for its lower label"
    if all_kept:
        assert vol.sum() == pytest.approx(np.prod(hi - lo), rel=1e-9), "the regions do not fill the box"
    return {}


@pytest.fixture(scope="module")
def nested_mesh():
    d = LabelDomain(nested())
    return d, generate(d, {"material": "all", "h_max": 8.0})


def test_nested_labels_are_conforming_regions_with_their_voxel_volumes(nested_mesh):
    d, m = nested_mesh
    r = check_labelled(m, d)
    assert sorted(m.region_names) == [0, 5, 9]
    assert m.region_names == {0: "label_0", 5: "label_5", 9: "label_9"}
    for name, reg in r["regions"].items():
        assert abs(reg["volume_error"]) < 0.02, (name, reg["volume"], reg["voxel_volume"])
    # the two interfaces, one patch each, named by label order; the sphere touches only 5
    inter = {k: v for k, v in r["patches"].items() if v["interface"]}
    assert sorted(inter) == ["label_0|label_5", "label_5|label_9"]
    print(f"nested: min dihedral {r['min_dihedral']:.2f} deg, mean q {r['mean_q']:.3f}")
    assert r["min_dihedral"] >= 10.0 and r["mean_q"] >= 0.75  # measured 15.3 and 0.773


def label_fields(lab: np.ndarray, values, p: np.ndarray) -> np.ndarray:
    """The labels' trilinear fields at points p (unit voxels at the origin), by scipy."""
    from scipy.ndimage import map_coordinates

    coords = (p[:, ::-1] - 0.5).T
    return np.stack([map_coordinates((lab == v).astype(float), coords, order=1, mode="nearest")
                     for v in values], 1)


def test_smoothing_keeps_interface_nodes_on_their_interface_and_junctions_fixed():
    """Smoothing moves a node between two labels only along their interface (the two fields
    equal, the largest there) and never a node of three or more labels (docs/labels.md)."""
    lab = thin_labels()
    d = LabelDomain(lab)
    rough = generate(d, {"material": "all", "h_max": 8.0, "smooth_iterations": 0})
    m = generate(d, {"material": "all", "h_max": 8.0})
    assert np.array_equal(rough.tets, m.tets) and np.array_equal(rough.region, m.region)
    pairs = np.unique(np.stack([m.tets.ravel(), np.repeat(m.region, 4)], 1), axis=0)
    junction = np.bincount(pairs[:, 0], minlength=len(m.points)) >= 3
    assert np.array_equal(m.points[junction], rough.points[junction])
    moved = np.any(m.points != rough.points, axis=1)
    on_box = np.any((m.points == np.array(d.box[0])) | (m.points == np.array(d.box[1])), axis=1)
    inter = m.face_patch >= FIRST_PAIR_PATCH
    rows = np.repeat(np.arange(len(m.faces))[inter], 3)
    nodes = m.faces[inter].ravel()
    keep = moved[nodes] & ~junction[nodes] & ~on_box[nodes]
    nodes, rows = nodes[keep], rows[keep]
    values = d.labels.tolist()
    F = label_fields(lab, values, m.points[nodes])
    ia = np.searchsorted(values, m.face_region[rows])
    ib = np.searchsorted(values, m.face_other[rows])
    fa, fb = F[np.arange(len(F)), ia], F[np.arange(len(F)), ib]
    checked = len(np.unique(nodes))
    worst = float(max(np.abs(fa - fb).max(), (F.max(axis=1) - np.minimum(fa, fb)).max()))
    print(f"interface nodes moved: {checked}, farthest off their interface: {worst:.2e} (field)")
    assert checked > 100 and worst < 0.01


def test_a_list_of_labels_keeps_their_regions_and_the_same_interfaces(nested_mesh):
    """The kept labels' tets are those of every label kept, before smoothing (which then sees
    the faces against the dropped label as a boundary)."""
    d, _ = nested_mesh
    full = generate(d, {"material": "all", "h_max": 8.0, "smooth_iterations": 0})
    m = generate(d, {"material": [5, 9], "h_max": 8.0, "region_names": {5: "cyl", 9: "ball"},
                     "smooth_iterations": 0})
    check_labelled(m, d, all_kept=False)
    assert sorted(np.unique(m.region).tolist()) == [5, 9]
    assert m.region_names == {5: "cyl", 9: "ball"}
    for lab in (5, 9):  # the same tets as with every label kept
        assert tet_volumes(m.points, m.tets)[m.region == lab].sum() == pytest.approx(
            tet_volumes(full.points, full.tets)[full.region == lab].sum(), rel=1e-12)
    # the cylinder's faces against the dropped label 0 are the patch label_0|cyl, bounding it
    pid = {v: k for k, v in m.patch_names.items()}
    assert np.all(m.face_region[m.face_patch == pid["label_0|cyl"]] == 5)
    assert np.count_nonzero(m.face_patch == pid["label_0|cyl"]) == np.count_nonzero(
        full.face_patch == {v: k for k, v in full.patch_names.items()}["label_0|label_5"])
    assert "cyl|ball" in m.patch_names.values() and np.count_nonzero(m.face_patch == 0) == 0


def test_thin_labels_and_six_labels_are_all_regions():
    lab = thin_labels()
    d = LabelDomain(lab)
    m = generate(d, {"material": "all", "h_max": 8.0})
    r = check_labelled(m, d)
    counts = d.voxel_counts
    assert sorted(m.region_names) == sorted(counts) == [-1, 0, 3, 4, 7, 11]
    for name, reg in r["regions"].items():
        assert reg["n_tets"] > 0, name
        if counts[reg["label"]] > 1000:
            assert abs(reg["volume_error"]) < 0.02, (name, reg["volume_error"])
    # the two-voxel plate (1536 voxels) is within 2 % above; the one-voxel sheet (976 voxels)
    # loses the corners where it crosses the plate, the sphere and the bar (measured -8.0 %)
    assert counts[4] > 1000 and counts[3] < 1000
    assert abs(r["regions"]["label_3"]["volume_error"]) < 0.1
    print(f"thin: min dihedral {r['min_dihedral']:.2f} deg, mean q {r['mean_q']:.3f}, "
          + ", ".join(f"{k} {v['volume_error']:+.4f}" for k, v in r["regions"].items()))


def test_three_phase_soil_scan():
    """A crop of the soil scan (tests/data/ct) in three phases by multi-Otsu (the fixture's
    provenance: tests/data/labels/README.md)."""
    lab = np.load(DATA / "soil_multiotsu3_32.npy")
    d = LabelDomain(lab)
    m = generate(d, {"material": "all", "region_names": {0: "pore", 1: "matrix", 2: "mineral"}})
    r = check_labelled(m, d)
    assert sorted(r["regions"]) == ["matrix", "mineral", "pore"]
    errs = {k: v["volume_error"] for k, v in r["regions"].items()}
    print(f"soil: min dihedral {r['min_dihedral']:.2f} deg, mean q {r['mean_q']:.3f}, {errs}")
    # measured: pore -0.94 %, matrix +1.86 %, mineral -2.33 % (the trilinear fields round the
    # one-voxel grains and pores of a noisy segmentation off: docs/labels.md)
    assert all(abs(e) < 0.025 for e in errs.values())
    assert r["min_dihedral"] >= 5.0   # measured 8.13
    assert r["mean_q"] >= 0.72        # measured 0.724


def test_labels_need_an_integer_volume_and_known_labels():
    with pytest.raises(InputError, match="integer labels"):
        LabelDomain(np.full((4, 4, 4), 0.5))
    d = LabelDomain(nested(12))
    with pytest.raises(InputError, match="no label 3"):
        generate(d, {"material": [3]})
    with pytest.raises(InputError, match="no label 4"):
        generate(d, {"material": "all", "region_names": {4: "x"}})
    with pytest.raises(InputError, match="patch name"):
        generate(d, {"material": "all", "region_names": {0: "xmin"}})


def test_two_phase_results_keep_int8_regions():
    from mesher.domain import VoxelDomain, InsideRule
    lab = nested(16)
    d = VoxelDomain(lab, rule=InsideRule("labels", labels=(9,)))
    m = generate(d, {"material": "both", "h_max": 8.0})
    assert m.region.dtype == np.int8 and sorted(np.unique(m.region)) == [0, 1]


@pytest.fixture(scope="module")
def small_labelled():
    lab = nested(12)
    lab[lab == 0] = 2  # labels 2, 5, 9 and a label 0 slab: label 0 needs a tag of its own in Gmsh
    lab[:, :, :2] = 0
    d = LabelDomain(lab)
    return generate(d, {"material": "all", "h_max": 4.0, "region_names": {5: "cyl"}})


@pytest.mark.parametrize("fmt", ["msh", "msh22"])
def test_gmsh_files_keep_every_label_as_its_tag(small_labelled, fmt, tmp_path):
    import meshio

    m = small_labelled
    path = tmp_path / f"m.{fmt}"
    from mesher.io.writers import write_mesh
    write_mesh(m, path, fmt)
    back = meshio.read(path, file_format="gmsh")
    names = {name: int(tag) for name, (tag, dim) in back.field_data.items() if dim == 3}
    # positive labels are their own tags; label 0 comes after the largest (9)
    assert names == {"label_0": 10, "label_2": 2, "cyl": 5, "label_9": 9}
    tags = np.concatenate([t for c, t in zip(back.cells, back.cell_data["gmsh:physical"]) if c.type == "tetra"])
    expect = np.where(m.region == 0, 10, m.region)
    assert np.array_equal(np.sort(tags), np.sort(expect))
    surf = {name for name, (tag, dim) in back.field_data.items() if dim == 2}
    assert {"label_0|label_2", "label_2|cyl", "cyl|label_9", "xmin"} <= surf


def test_vtu_xdmf_and_abaqus_keep_every_label(small_labelled, tmp_path):
    import meshio

    from mesher.io.writers import write_mesh
    m = small_labelled
    write_mesh(m, tmp_path / "m.vtu")
    v = meshio.read(tmp_path / "m.vtu")
    assert np.array_equal(v.cell_data["region"][0], m.region)
    assert {k: int(np.ravel(x)[0]) for k, x in v.field_data.items()} == {
        "label_0": 0, "label_2": 2, "cyl": 5, "label_9": 9}
    write_mesh(m, tmp_path / "m.xdmf")
    x = meshio.read(tmp_path / "m.xdmf")
    assert np.array_equal(x.cell_data["region"][0], m.region)
    f = meshio.read(tmp_path / "m_facets.xdmf")
    assert np.array_equal(f.cell_data["patch"][0], m.face_patch)
    assert "cyl" in (tmp_path / "m.xdmf").read_text()
    assert "label_5|label_9" not in (tmp_path / "m_facets.xdmf").read_text()  # named cyl|label_9
    assert "cyl|label_9" in (tmp_path / "m_facets.xdmf").read_text()
    write_mesh(m, tmp_path / "m.inp")
    a = meshio.read(tmp_path / "m.inp")
    for lab, name in m.region_names.items():
        assert len(a.cell_sets[name][0]) == np.count_nonzero(m.region == lab)


def test_cli_meshes_a_labelled_volume(tmp_path):
    import json
    import subprocess
    import sys

    np.save(tmp_path / "lab.npy", nested(12).astype(np.uint8))
    out = subprocess.run([sys.executable, "-m", "mesher.cli", "mesh", str(tmp_path / "lab.npy"),
                          "-o", str(tmp_path / "m.vtu"), "-q", "--material", "all", "--region-names", "0=pore,5=cyl",
                          "--h-max", "4", "--stats", str(tmp_path / "s.json")],
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    s = json.loads((tmp_path / "s.json").read_text())
    assert sorted(s["regions"]) == ["cyl", "label_9", "pore"]
    # (the sphere of 2.6 voxels' radius, 0.09 % of the voxels, is far from its voxel count)
    assert abs(s["regions"]["pore"]["volume_error"]) < 0.02 and abs(s["regions"]["cyl"]["volume_error"]) < 0.02
    assert "pore|cyl" in s["patches"] and s["patches"]["pore|cyl"]["area"] > 0
    bad = subprocess.run([sys.executable, "-m", "mesher.cli", "mesh", str(tmp_path / "lab.npy"),
                          "-o", str(tmp_path / "m.vtu"), "-q", "--material", "all", "--region-names", "0=pore,0x=cyl"],
                         capture_output=True, text=True)
    assert bad.returncode != 0 and len(bad.stderr.strip().splitlines()) == 1, bad.stderr


def test_planar_interfaces_have_their_exact_area():
    """Labels 0 | 1 split at x = 6 (between voxel centres), a 6x6x3 grain of label 7 two voxels
    away from label 1: the interface 0|1 is the plane, 12 x 12; 1 and 7 do not touch."""
    lab = np.zeros((12, 12, 12), np.uint8)
    lab[:, :, 6:] = 1
    lab[3:9, 3:9, 1:4] = 7
    d = LabelDomain(lab)
    m = generate(d, {"material": "all", "h_max": 4.0})
    check_labelled(m, d)
    patches = label_stats(m)["patches"]
    assert patches["label_0|label_1"]["area"] == pytest.approx(144.0, rel=1e-9)
    assert "label_1|label_7" not in patches and patches["label_0|label_7"]["area"] > 0


def test_hundreds_of_labels_of_any_values():
    """512 labels (cubes of 3 voxels, values -5000 .. 13907 in a random order): every one a
    region, every pair of touching cubes an interface patch, conforming."""
    n, b = 24, 3
    z, y, x = np.mgrid[0:n, 0:n, 0:n]
    blocks = (z // b) * 64 + (y // b) * 8 + x // b
    values = np.random.default_rng(0).permutation(512) * 37 - 5000
    d = LabelDomain(values[blocks].astype(np.int32))
    m = generate(d, {"material": "all", "h_max": 4.0})
    check_labelled(m, d)
    assert sorted(np.unique(m.region).tolist()) == sorted(values.tolist())
    inter = [k for k, v in label_stats(m)["patches"].items() if v["interface"]]
    # cubes touching across a face (3 * 7 * 64 = 1344 pairs), an edge or a corner meet in
    # interfaces; 2244 pairs share a triangle of the mesh
    assert len(inter) >= 3 * 7 * 64


def test_a_label_too_small_for_h_min_is_reported_vanished():
    """One voxel of label 5 at h_min = 4 voxels: no tets, listed with vanished true; the label
    meshed before it still gets its half of the box (a clip with no node outside still assigns
    its open tets)."""
    import jsonschema

    from mesher.pipeline import finite
    from mesher.stats import compute_stats
    lab = np.zeros((16, 16, 16), np.int32)
    lab[:, :, 8:] = 1
    lab[4, 4, 3] = 5
    d = LabelDomain(lab)
    m = generate(d, {"material": "all", "h_max": 8.0, "h_min": 4.0})
    check_labelled(m, d)
    st = finite(compute_stats(m))
    jsonschema.validate(st, json.loads((Path(__file__).resolve().parents[2] / "openapi" / "stats.schema.json").read_text()))
    assert st["regions"]["label_5"]["vanished"] and st["regions"]["label_5"]["n_tets"] == 0
    for name in ("label_0", "label_1"):
        assert st["regions"][name]["volume"] == pytest.approx(2048.0, rel=1e-9)


def test_grey_data_in_phases_by_multi_otsu_and_thresholds(tmp_path):
    """The soil crop's grey values in three phases by multiotsu:3 are the fixture's labels (made
    the same way, tests/data/labels/README.md); thresholds given by hand make the same labels."""
    from mesher.io import load_domain
    grey = np.load(Path(__file__).resolve().parents[1] / "data" / "ct" / "soil_100x128x128.npy")
    np.save(tmp_path / "grey.npy", grey[30:62, 40:72, 40:72])
    fixture = np.load(DATA / "soil_multiotsu3_32.npy")
    d = load_domain(tmp_path / "grey.npy", {"material": "all", "phases": "multiotsu:3"})
    assert np.array_equal(d.array, fixture)
    assert d.info["phases"]["thresholds"] == [109.0, 170.0]
    d2 = load_domain(tmp_path / "grey.npy", {"material": "all", "phases": [109, 170]})
    assert np.array_equal(d2.array, fixture)
    with pytest.raises(InputError, match="phases"):
        load_domain(tmp_path / "grey.npy", {"material": "both", "phases": "multiotsu:3"})
    with pytest.raises(InputError, match="increasing"):
        load_domain(tmp_path / "grey.npy", {"material": "all", "phases": [170, 109]})
    with pytest.raises(InputError, match="phases"):
        np.save(tmp_path / "float.npy", grey[:8, :8, :8].astype(np.float32))
        load_domain(tmp_path / "float.npy", {"material": "all"})


def test_three_phase_fiberform_scan_by_multi_otsu(tmp_path):
    """A 32³ crop of the FiberForm scan (tests/data/ct/README.md) in three phases, multiotsu:3
    straight from its grey values."""
    import tifffile

    from mesher.io import load_domain
    grey = tifffile.imread(Path(__file__).resolve().parents[1] / "data" / "ct" / "fiberform_100.tif")
    np.save(tmp_path / "ff.npy", grey[30:62, 30:62, 30:62])
    opts = {"material": "all", "phases": "multiotsu:3", "region_names": {0: "void", 1: "binder", 2: "fibre"}}
    d = load_domain(tmp_path / "ff.npy", opts)
    m = generate(d, opts)
    r = check_labelled(m, d)
    errs = {k: v["volume_error"] for k, v in r["regions"].items()}
    print(f"fiberform: min dihedral {r['min_dihedral']:.2f} deg, mean q {r['mean_q']:.3f}, {errs}")
    assert sorted(errs) == ["binder", "fibre", "void"]
    assert all(abs(e) < 0.02 for e in errs.values())   # measured -0.17 %, +0.11 %, -0.07 %
    assert r["min_dihedral"] >= 5.0 and r["mean_q"] >= 0.72  # measured 14.1, 0.751


def test_the_same_mesh_on_one_and_two_threads_and_one_label():
    d = LabelDomain(thin_labels(16))
    a, b = (generate(d, {"material": "all", "h_max": 8.0, "threads": t}) for t in (1, 2))
    for k in ("points", "tets", "region", "faces", "face_patch", "face_region"):
        assert np.array_equal(getattr(a, k), getattr(b, k)), k
    one = generate(LabelDomain(np.full((8, 8, 8), 4, np.int16)), {"material": "all", "h_max": 4.0})
    assert np.unique(one.region).tolist() == [4] and set(np.unique(one.face_patch)) == set(range(1, 7))
    assert tet_volumes(one.points, one.tets).sum() == pytest.approx(512.0, rel=1e-12)


def test_four_labels_meeting_at_a_quadruple_point():
    """1: x, y < 8; 2: x >= 8 > y; 3: y >= 8 > z; 4: y, z >= 8 (16³ voxels). The fields' four
    largest tie at (8, 8, 8): a node of the mesh there, every region conforming. The interface
    1|2 is the plane x = 8 up to the triple line with 3 and 4, where 0.5 (8.5 - y) = y - 7.5
    (y = 47/6): 16 x 47/6 (and 3|4 alike, from y = 49/6 on); the regions fill the box."""
    n, c = 16, 8
    z, y, x = np.mgrid[0:n, 0:n, 0:n]
    lab = np.where(y < c, np.where(x < c, 1, 2), np.where(z < c, 3, 4)).astype(np.int32)
    d = LabelDomain(lab)
    m = generate(d, {"material": "all", "h_max": 4.0})
    r = check_labelled(m, d)
    assert np.count_nonzero(np.all(m.points == [8.0, 8.0, 8.0], axis=1)) == 1
    for pair in ("label_1|label_2", "label_3|label_4"):
        assert r["patches"][pair]["area"] == pytest.approx(16 * 47 / 6, rel=0.01), pair
    assert all(abs(v["volume_error"]) < 0.005 for v in r["regions"].values())
    print(f"quadruple: min dihedral {r['min_dihedral']:.2f} deg, mean q {r['mean_q']:.3f}")


@pytest.mark.parametrize("spacing", [1e-6, 0.5, 1e6])
def test_any_voxel_size_gives_the_same_mesh_scaled(spacing):
    """Meshed in voxel units and mapped back: the mesh of voxels of size s and origin o is the
    mesh of unit voxels scaled by s and moved by o."""
    lab = nested(12)
    unit = generate(LabelDomain(lab), {"material": "all", "h_max": 4.0})
    o = np.array([3.0, -2.0, 7.0]) * spacing
    m = generate(LabelDomain(lab, (spacing,) * 3, tuple(o)), {"material": "all", "h_max": 4.0 * spacing})
    assert np.array_equal(m.tets, unit.tets) and np.array_equal(m.region, unit.region)
    assert np.allclose(m.points, o + unit.points * spacing, rtol=1e-12, atol=1e-12 * spacing)
