"""OpenFOAM reads our files as they are: checkMesh on our polyMesh case, on gmshToFoam of our
ASCII Gmsh 2.2 file and on fluent3DMeshToFoam of our Fluent file; patch names, types and face
counts as we wrote them; cellZones per region. Skipped with the reason where OpenFOAM is absent
(Debian's ``openfoam`` package; .ci/run installs it)."""
from __future__ import annotations

import re

import numpy as np
import pytest

import mesher
from mesher.domain import CsgDomain
from mesher.io.writers import write_mesh

from .support import check_mesh, empty_case, foam, foam_patches, need_openfoam

#: a cylinder of radius 0.3 along x through a 1 x 0.8 x 0.8 box: the fluid of a pipe; with
#: flow_axis x its caps are the inlet and the outlet
PIPE = {"box": {"min": [0, -0.4, -0.4], "max": [1, 0.4, 0.4]},
        "shape": {"cylinder": {"p0": [-1, 0, 0], "p1": [2, 0, 0], "radius": 0.3}}}
#: two phases: a sphere in the unit box, both meshed (an interface between two regions)
TWO_PHASE = {"box": {"min": [0, 0, 0], "max": [1, 1, 1]},
             "shape": {"sphere": {"center": [0.5, 0.5, 0.5], "radius": 0.3}}}


@pytest.fixture(scope="module", autouse=True)
def _openfoam():
    need_openfoam()


@pytest.fixture(scope="module")
def pipe():
    return mesher.generate(CsgDomain(PIPE), {"h_max": 0.2, "h_min": 0.05, "flow_axis": "x"})


@pytest.fixture(scope="module")
def two_phase():
    return mesher.generate(CsgDomain(TWO_PHASE), {"h_max": 0.25, "h_min": 0.06, "material": "both"})


def _ours(mesh) -> dict[str, int]:
    return {name: int(np.count_nonzero(mesh.face_patch == pid))
            for pid, name in mesh.patch_names.items() if np.any(mesh.face_patch == pid)}


def _cell_zones(case) -> dict[str, int]:
    text = (case / "constant" / "polyMesh" / "cellZones").read_text()
    return {name: int(n) for name, n in
            re.findall(r"(\w+)\s*\{\s*type\s+cellZone;\s*cellLabels\s+List<label>\s+(\d+)", text)}


@pytest.mark.parametrize("ascii", [False, True], ids=["binary", "ascii"])
def test_checkmesh_ok_on_our_foam_case(tmp_path, pipe, ascii):
    case = tmp_path / "pipe"
    write_mesh(pipe, case, "foam", options={"ascii": ascii})
    cm = check_mesh(case)
    assert cm.ok and cm.failed == 0, cm.summary() + "\n" + cm.text[-3000:]
    assert cm.regions == 1
    assert f"cells:            {pipe.n_tets}" in cm.text
    patches = foam_patches(case)
    assert patches == {"interface": ("wall", _ours(pipe)["interface"]),
                       "inlet": ("patch", _ours(pipe)["inlet"]),
                       "outlet": ("patch", _ours(pipe)["outlet"])}
    assert _cell_zones(case) == {pipe.region_names[0]: pipe.n_tets}


def test_checkmesh_ok_on_two_regions_with_zones(tmp_path, two_phase):
    case = tmp_path / "two"
    write_mesh(two_phase, case, "foam", options={"patch_types": {"xmin": "symmetry", "ymax": "wall"}})
    cm = check_mesh(case)
    assert cm.ok and cm.failed == 0, cm.summary()
    patches = foam_patches(case)
    ours = _ours(two_phase)
    assert patches["xmin"] == ("symmetry", ours["xmin"])
    assert patches["ymax"] == ("wall", ours["ymax"])
    assert patches["xmax"] == ("patch", ours["xmax"])
    assert "interface" not in patches  # between the two regions: internal faces, a faceZone
    text = (case / "constant" / "polyMesh" / "faceZones").read_text()
    assert re.search(rf"interface\s*\{{\s*type faceZone;\s*faceLabels\s+List<label>\s+{ours['interface']}\b", text)
    zones = _cell_zones(case)
    assert zones == {name: int(np.count_nonzero(two_phase.region == rid))
                     for rid, name in two_phase.region_names.items()}


def test_gmshtofoam_reads_our_ascii_msh22(tmp_path, pipe):
    case = empty_case(tmp_path / "g")
    (msh,) = write_mesh(pipe, tmp_path / "pipe.msh", "msh22", options={"ascii": True})
    assert msh.read_bytes().startswith(b"$MeshFormat\n2.2 0 8\n")
    out = foam(["gmshToFoam", str(msh), "-case", str(case)], case).stdout
    assert "End" in out
    cm = check_mesh(case)
    assert cm.ok and cm.failed == 0, cm.summary()
    assert {k: v[1] for k, v in foam_patches(case).items()} == _ours(pipe)


def test_gmshtofoam_refuses_the_binary_file(tmp_path, pipe):
    """Why the ASCII option exists: the default (binary) file is not for gmshToFoam."""
    case = empty_case(tmp_path / "g")
    (msh,) = write_mesh(pipe, tmp_path / "pipe.msh", "msh22")
    p = foam(["gmshToFoam", str(msh), "-case", str(case)], case, check=False)
    assert p.returncode != 0 and "ascii" in (p.stdout + p.stderr).lower()


@pytest.mark.parametrize("which", ["pipe", "two_phase"])
def test_fluent3dmeshtofoam_reads_our_fluent_file(tmp_path, request, which):
    mesh = request.getfixturevalue(which)
    case = empty_case(tmp_path / "f")
    (msh,) = write_mesh(mesh, tmp_path / "m.msh", "fluent")
    out = foam(["fluent3DMeshToFoam", str(msh), "-case", str(case)], case).stdout
    assert "End" in out
    cm = check_mesh(case)
    assert cm.ok and cm.failed == 0, cm.summary()
    assert f"cells:            {mesh.n_tets}" in cm.text
    patches = foam_patches(case)
    ours = _ours(mesh)
    if which == "pipe":
        assert patches == {"inlet": ("patch", ours["inlet"]), "outlet": ("patch", ours["outlet"]),
                           "interface": ("wall", ours["interface"])}
        assert _cell_zones(case) == {mesh.region_names[0]: mesh.n_tets}
    else:
        assert {k: v[1] for k, v in patches.items()} == {k: v for k, v in ours.items() if k != "interface"}
        assert _cell_zones(case) == {name: int(np.count_nonzero(mesh.region == rid))
                                     for rid, name in mesh.region_names.items()}
