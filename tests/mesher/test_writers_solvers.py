"""The finite-volume writers (foam, fluent) checked without any solver: OpenFOAM's ordering and
orientation rules on our polyMesh, the same mesh in binary and ASCII, the Fluent file's counts
and zones; one format list everywhere; names of the downloads; what ``bccmesh stats`` says of
the Gmsh 2.2 and XDMF files. The solvers themselves read the files in tests/solvers."""
from __future__ import annotations

import json
import re
import zipfile

import numpy as np
import pytest

from mesher import compute_stats, write_mesh
from mesher.errors import InputError
from mesher.io.writers import format_for, write_download, writers
from mesher.io.writers._cellfaces import TET_FACES
from mesher.stats import read_mesh
from test_writers_meshes import box_mesh


@pytest.fixture(scope="module")
def two_phase():
    return box_mesh(3, split_x=0.5)


def read_foam_list(path, dtype, ncomp=1, ascii_row=None):
    """The values of an OpenFOAM list file, binary or ASCII."""
    data = path.read_bytes()
    body = data[data.index(b"}\n\n") + 3:]
    head, _, rest = body.partition(b"\n(")
    n = int(head.split()[-1])
    if b"format      binary" in data[:400]:
        a = np.frombuffer(rest[:n * ncomp * np.dtype(dtype).itemsize], dtype=dtype)
    else:
        text = rest[:rest.rindex(b")")].decode()
        a = np.array(re.findall(r"[-+\d.eE]+", text.replace("3(", "(")), dtype=float).astype(dtype)
    return a.reshape(n, ncomp) if ncomp > 1 else a


def read_foam(case):
    pm = case / "constant" / "polyMesh"
    points = read_foam_list(pm / "points", "<f8", 3)
    owner = read_foam_list(pm / "owner", "<i4")
    neighbour = read_foam_list(pm / "neighbour", "<i4")
    raw = (pm / "faces").read_bytes()
    if b"faceCompactList" in raw[:400]:
        body = raw[raw.index(b"}\n\n") + 3:]
        head, _, rest = body.partition(b"\n(")
        n_off = int(head.split()[-1])
        offsets = np.frombuffer(rest[:4 * n_off], "<i4")
        rest = rest[4 * n_off:]
        head, _, rest = rest.partition(b"\n(")
        labels = np.frombuffer(rest[:4 * int(head.split()[-1])], "<i4")
        assert np.all(np.diff(offsets) == 3)
        faces = labels.reshape(-1, 3)
    else:
        faces = read_foam_list(pm / "faces", "<i4", 3)
    boundary = (pm / "boundary").read_text()
    patches = {m[0]: (m[1], int(m[2]), int(m[3])) for m in re.findall(
        r"(\w+)\s*\{\s*type\s+(\w+);[^}]*?nFaces\s+(\d+);\s*startFace\s+(\d+);", boundary)}
    return points, faces, owner, neighbour, patches


@pytest.mark.parametrize("ascii", [False, True], ids=["binary", "ascii"])
def test_foam_follows_openfoams_rules(tmp_path, two_phase, ascii):
    m = two_phase
    files = write_mesh(m, tmp_path / "case", "foam", options={"ascii": ascii})
    assert {f.name for f in files} == {"points", "faces", "owner", "neighbour", "boundary",
                                       "cellZones", "faceZones", "controlDict", "fvSchemes",
                                       "fvSolution"}
    points, faces, owner, neighbour, patches = read_foam(tmp_path / "case")
    np.testing.assert_array_equal(points, m.points)
    ni = len(neighbour)
    # every tet face once: 4 per tet, internal ones counted twice
    assert 4 * m.n_tets == 2 * ni + (len(faces) - ni)
    assert np.all(owner[:ni] < neighbour)
    # upper-triangular: sorted by owner, then by neighbour
    order = np.lexsort((neighbour, owner[:ni]))
    np.testing.assert_array_equal(order, np.arange(ni))
    # every face's right-hand normal points out of its owner: away from the owner's centroid
    centre = m.points[m.tets].mean(axis=1)
    p = points[faces]
    normal = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    assert np.all(np.einsum("ij,ij->i", normal, p.mean(axis=1) - centre[owner]) > 0)
    # patches follow the internal faces, back to back, with our counts and default types
    start = ni
    for name, (kind, n, s) in patches.items():
        assert s == start
        start += n
        pid = next(k for k, v in m.patch_names.items() if v == name)
        assert n == np.count_nonzero(m.face_patch == pid)
        assert kind == "patch"  # box faces
    assert start == len(faces)
    assert "interface" not in patches  # between two regions: internal
    zones = (tmp_path / "case" / "constant" / "polyMesh" / "faceZones").read_text()
    assert re.search(rf"interface\s*\{{\s*type faceZone;\s*faceLabels\s+List<label>\s+"
                     rf"{np.count_nonzero(m.face_patch == 0)}\b", zones)


def test_foam_binary_and_ascii_hold_the_same_mesh(tmp_path, two_phase):
    write_mesh(two_phase, tmp_path / "b", "foam")
    write_mesh(two_phase, tmp_path / "a", "foam", options={"ascii": True})
    for x, y in zip(read_foam(tmp_path / "b"), read_foam(tmp_path / "a")):
        if isinstance(x, dict):
            assert x == y
        else:
            np.testing.assert_array_equal(x, y)


def test_foam_patch_types_and_a_users_case_kept(tmp_path, two_phase):
    case = tmp_path / "case"
    (case / "system").mkdir(parents=True)
    (case / "system" / "controlDict").write_text("mine\n")
    write_mesh(two_phase, case, "foam", options={"patch_types": "xmin=symmetry, ymax=wall"})
    assert (case / "system" / "controlDict").read_text() == "mine\n"
    patches = read_foam(case)[4]
    assert patches["xmin"][0] == "symmetry" and patches["ymax"][0] == "wall"
    assert patches["xmax"][0] == "patch"
    # writing again replaces the whole polyMesh, and leaves no temporary folder
    write_mesh(two_phase, case, "foam")
    assert read_foam(case)[4]["xmin"][0] == "patch"
    assert sorted(p.name for p in (case / "constant").iterdir()) == ["polyMesh"]
    with pytest.raises(InputError, match="patch_types"):
        write_mesh(two_phase, case, "foam", options={"patch_types": {"xmin": "inlet"}})
    with pytest.raises(InputError, match="no patch named 'xmn'"):
        write_mesh(two_phase, case, "foam", options={"patch_types": {"xmn": "wall"}})


def test_a_tets_faces_are_outward():
    """TET_FACES of a positively oriented tet: each right-hand normal points away from it."""
    p = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    for f in TET_FACES:
        a, b, c = p[f]
        other = p[[i for i in range(4) if i not in f][0]]
        assert np.dot(np.cross(b - a, c - a), other - a) < 0


def test_fluent_file_counts_and_zones(tmp_path, two_phase):
    m = two_phase
    (path,) = write_mesh(m, tmp_path / "m.msh", "fluent")
    text = path.read_text()
    n_faces = (4 * m.n_tets + np.count_nonzero(np.isin(m.face_patch, list(range(1, 7))))) // 2
    assert f"(10 (0 1 {m.n_points:x} 0 3))" in text
    assert f"(12 (0 1 {m.n_tets:x} 0 0))" in text
    assert f"(13 (0 1 {n_faces:x} 0 0))" in text
    zones = re.findall(r"\(45 \((\d+) ([\w-]+) ([\w-]+)\)\(\)\)", text)
    kinds = {name: kind for _, kind, name in zones}
    assert kinds == {"solid": "solid", "fluid": "fluid", "interior": "interior",
                     "interface": "interior", **{n: "pressure-outlet" for n in
                                                 ("xmin", "xmax", "ymin", "ymax", "zmin", "zmax")}}
    # each face section's count is its zone's faces, and the sections tile 1..n_faces
    sections = re.findall(r"\(13 \(([0-9a-f]+) ([0-9a-f]+) ([0-9a-f]+) ([0-9a-f]+) 3\)\(\n(.*?)\)\)",
                          text, re.S)
    first = 1
    for _zone, a, b, _bc, body in sections:
        assert int(a, 16) == first
        assert len(body.strip().splitlines()) == int(b, 16) - int(a, 16) + 1
        first = int(b, 16) + 1
    assert first == n_faces + 1


def test_one_format_list_everywhere():
    """The registry is the one list: the CLI's --format, bccmesh submit's, the service's
    downloads and the OpenAPI document follow it."""
    from mesher.cli import build_parser
    from jobs import defaults
    from service.app import create_app

    names = list(writers())
    assert names == ["msh", "msh22", "vtu", "xdmf", "inp", "foam", "fluent"]
    # the downloads: every format, and the vtu's second file
    downloads = ["msh", "msh22", "vtu", "vtu_patches", "xdmf", "inp", "foam", "fluent"]
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command").choices
    fmt = next(a for a in sub["mesh"]._actions if a.dest == "format")
    assert list(fmt.choices) == names
    fmt = next(a for a in sub["submit"]._actions if a.dest == "format")
    assert list(fmt.choices) == downloads
    assert list(defaults.MESH_FILES) == downloads
    doc = create_app().openapi()
    params = doc["paths"]["/v1/jobs/{job_id}/mesh"]["get"]["parameters"]
    enum = next(p for p in params if p["name"] == "format")["schema"]["enum"]
    assert enum == downloads


def test_download_names_are_distinct_and_open_in_their_readers():
    ws = writers()
    names = {f: w.download_name("job") for f, w in ws.items()}
    assert names == {"msh": "job.msh", "msh22": "job-msh22.msh", "vtu": "job.vtu",
                     "xdmf": "job-xdmf.zip", "inp": "job.inp", "foam": "job-foam.zip",
                     "fluent": "job-fluent.msh"}
    assert format_for("a.msh") == "msh" and format_for("a.msh22") == "msh22"


def test_foam_download_is_a_zip_of_the_case(tmp_path, two_phase):
    z = write_download(two_phase, tmp_path, "foam")
    assert z.name == "mesh-foam.zip"
    with zipfile.ZipFile(z) as f:
        names = set(f.namelist())
    assert {"mesh/constant/polyMesh/points", "mesh/constant/polyMesh/boundary",
            "mesh/system/controlDict"} <= names
    x = write_download(two_phase, tmp_path, "xdmf")
    with zipfile.ZipFile(x) as f:
        assert set(f.namelist()) == {"mesh.xdmf", "mesh.h5", "mesh_facets.xdmf",
                                       "mesh_facets.h5"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mesh-foam.zip", "mesh-xdmf.zip"]


def test_stats_of_a_gmsh22_file_name_its_format(tmp_path, two_phase):
    (path,) = write_mesh(two_phase, tmp_path / "m.msh", "msh22")
    s = compute_stats(read_mesh(path))
    assert s["preprocessing"] == {"source": "m.msh", "format": "msh22", "encoding": "binary"}
    assert set(s["regions"]) == {"solid", "fluid"}
    (path,) = write_mesh(two_phase, tmp_path / "a.msh", "msh", options={"ascii": True})
    assert compute_stats(read_mesh(path))["preprocessing"]["encoding"] == "ascii"


def test_stats_of_our_xdmf_name_regions_and_patches_as_written(tmp_path, two_phase):
    m = two_phase
    m2 = type(m)(**{**m.__dict__, "region_names": {0: "grain", 1: "pore"}})
    (path, *_files) = write_mesh(m2, tmp_path / "m.xdmf")
    s = compute_stats(read_mesh(path))
    assert {k: v["n_tets"] for k, v in s["regions"].items()} == {
        "grain": int(np.count_nonzero(m.region == 0)), "pore": int(np.count_nonzero(m.region == 1))}
    assert {k: v["n_faces"] for k, v in s["patches"].items()} == {
        name: int(np.count_nonzero(m.face_patch == pid)) for pid, name in m.patch_names.items()}
    assert s["preprocessing"]["format"] == "xdmf"


def test_meshio_reads_both_xdmf_files_with_cells_tags_and_names(tmp_path, two_phase):
    """One grid per file, as meshio's XDMF reader takes them (dolfinx reads the same files:
    tests/solvers/test_fenicsx.py): the tets with their regions, the boundary triangles on
    the same points with their patches, the names as field data {name: [id, dim]}."""
    import meshio

    m = two_phase
    (path, facets, *h5) = write_mesh(m, tmp_path / "m.xdmf")
    assert facets.name == "m_facets.xdmf" and [f.name for f in h5] == ["m.h5", "m_facets.h5"]
    r = meshio.read(str(path))
    assert [c.type for c in r.cells] == ["tetra"]
    np.testing.assert_array_equal(r.points, m.points)
    np.testing.assert_array_equal(r.cells[0].data, m.tets)
    np.testing.assert_array_equal(r.cell_data["region"][0], m.region)
    assert {k: [int(x) for x in v] for k, v in r.field_data.items()} == {
        name: [rid, 3] for rid, name in m.region_names.items()}
    f = meshio.read(str(facets))
    assert [c.type for c in f.cells] == ["triangle"]
    np.testing.assert_array_equal(f.points, m.points)
    np.testing.assert_array_equal(f.cells[0].data, m.faces)
    np.testing.assert_array_equal(f.cell_data["patch"][0], m.face_patch)
    assert {k: [int(x) for x in v] for k, v in f.field_data.items()} == {
        name: [pid, 2] for pid, name in m.patch_names.items()}


def test_cli_writes_foam_and_ascii_and_refuses_a_bad_patch_type(tmp_path, capsys):
    from mesher.cli import main

    spec = tmp_path / "ball.json"
    spec.write_text(json.dumps({"box": {"min": [0, 0, 0], "max": [1, 1, 1]},
                                "shape": {"sphere": {"center": [0.5, 0.5, 0.5], "radius": 0.3}}}))
    args = [str(spec), "--h-max", "0.25", "--h-min", "0.1", "-q"]
    assert main(["mesh", *args, "-o", str(tmp_path / "case"), "--format", "foam", "--ascii",
                 "--patch-types", "interface=symmetry"]) == 0
    faces = (tmp_path / "case" / "constant" / "polyMesh" / "faces").read_text()
    assert "format      ascii;" in faces and "class       faceList;" in faces
    assert re.search(r"interface\s*\{\s*type\s+symmetry;",
                     (tmp_path / "case" / "constant" / "polyMesh" / "boundary").read_text())
    assert main(["mesh", *args, "-o", str(tmp_path / "m.msh"), "--format", "msh22", "--ascii"]) == 0
    assert (tmp_path / "m.msh").read_bytes().startswith(b"$MeshFormat\n2.2 0 8\n")
    assert main(["mesh", *args, "-o", str(tmp_path / "f.msh"), "--format", "fluent"]) == 0
    assert (tmp_path / "f.msh").read_text().startswith('(0 "bccmesh')
    capsys.readouterr()
    assert main(["mesh", *args, "-o", str(tmp_path / "x"), "--format", "foam",
                 "--patch-types", "xmin=outflow"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--patch-types" in err[0] and "Traceback" not in err[0]
