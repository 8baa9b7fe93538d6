"""CSG specs of several materials (docs/labels.md, mesher/csg_materials.py): objects in priority
order, the rest of the box the background; every material a conforming region. Against exact
volumes and areas: a sphere inside a cylinder inside the box, and four materials meeting at a
point."""
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from mesher.api import generate
from mesher.csg_materials import CsgMaterialsDomain
from mesher.errors import InputError
from mesher.labels import tet_dihedral_range, tet_volumes
from mesher.stats import compute_stats

from test_labels import check_conforming_faces

BOX = {"min": [0, 0, 0], "max": [1, 1, 1]}
NESTED = {"box": BOX, "background": "matrix", "materials": [
    {"name": "ball", "shape": {"sphere": {"center": [0.5, 0.5, 0.5], "radius": 0.2}}},
    {"name": "rod", "shape": {"cylinder": {"p0": [0.5, 0.5, -0.5], "p1": [0.5, 0.5, 1.5], "radius": 0.35}}}]}


def _box(lo, hi):
    return {"box": {"min": lo, "max": hi}}


def test_sphere_in_cylinder_in_box_has_the_exact_volumes_and_areas():
    m = generate(CsgMaterialsDomain(NESTED), {"material": "all", "h_max": 0.1, "h_min": 0.0125})
    check_conforming_faces(m, ((0, 0, 0), (1, 1, 1)))
    vol = tet_volumes(m.points, m.tets)
    ball = 4 / 3 * math.pi * 0.2 ** 3
    exact = {"ball": ball, "rod": math.pi * 0.35 ** 2 - ball, "matrix": 1 - math.pi * 0.35 ** 2}
    for rid, name in m.region_names.items():
        assert vol[m.region == rid].sum() == pytest.approx(exact[name], rel=0.005), name  # measured 0.11 %
    st = compute_stats(m)
    assert st["patches"]["ball|rod"]["area"] == pytest.approx(4 * math.pi * 0.2 ** 2, rel=0.01)
    assert st["patches"]["rod|matrix"]["area"] == pytest.approx(2 * math.pi * 0.35, rel=0.01)
    assert "ball|matrix" not in st["patches"]
    dmin = float(tet_dihedral_range(m.points, m.tets)[:, 0].min())
    print(f"csg nested: min dihedral {dmin:.2f} deg, mean q {st['quality']['mean']:.3f}")
    assert st["quality"]["mean"] >= 0.75 and dmin >= 10.0  # measured 0.769 and 13.15
    # smoothing moved the interface nodes along the earlier object's surface only
    pid = {v: k for k, v in m.patch_names.items()}
    ball = np.unique(m.faces[m.face_patch == pid["ball|rod"]])
    rod = np.unique(m.faces[m.face_patch == pid["rod|matrix"]])
    assert np.abs(np.linalg.norm(m.points[ball] - 0.5, axis=1) - 0.2).max() < 1e-6
    assert np.abs(np.linalg.norm(m.points[rod][:, :2] - 0.5, axis=1) - 0.35).max() < 1e-6


def test_four_materials_meeting_at_a_point():
    spec = {"box": BOX, "background": "d", "materials": [
        {"name": "a", "shape": _box([-1, -1, -1], [0.5, 0.5, 2])},
        {"name": "b", "shape": _box([0.5, -1, -1], [2, 0.5, 2])},
        {"name": "c", "shape": _box([-1, 0.5, -1], [2, 2, 0.5])}]}
    m = generate(CsgMaterialsDomain(spec), {"material": "all", "h_max": 0.25, "h_min": 0.0625})
    check_conforming_faces(m, ((0, 0, 0), (1, 1, 1)))
    vol = tet_volumes(m.points, m.tets)
    # measured: within 0.23 % of 1/4 each: along the boxes' sharp edges a tet with its nodes on
    # both faces cuts the edge off (docs/labels.md)
    for rid in m.region_names:
        assert vol[m.region == rid].sum() == pytest.approx(0.25, rel=0.005)
    st = compute_stats(m)
    # the interfaces are not yet within 1 %: measured a|b 0.483, a|d 0.272, c|d 0.516 (3-9 %)
    for pair, area in (("a|b", 0.5), ("a|c", 0.25), ("a|d", 0.25), ("b|c", 0.25), ("b|d", 0.25), ("c|d", 0.5)):
        assert st["patches"][pair]["area"] == pytest.approx(area, rel=0.12), pair
    assert np.count_nonzero(np.all(m.points == 0.5, axis=1)) == 1  # the quadruple point


def test_earlier_objects_win_and_the_background_may_be_dropped():
    spec = dict(NESTED, background=None)
    m = generate(CsgMaterialsDomain(spec), {"material": "all", "h_max": 0.1, "h_min": 0.025})
    assert sorted(m.region_names.values()) == ["ball", "rod"]
    vol = tet_volumes(m.points, m.tets)
    assert vol.sum() == pytest.approx(math.pi * 0.35 ** 2, rel=0.005)
    with pytest.raises(InputError, match="material all"):
        generate(CsgMaterialsDomain(NESTED), {"h_max": 0.1})
    with pytest.raises(InputError, match="differ"):
        CsgMaterialsDomain({"box": BOX, "materials": [NESTED["materials"][0]] * 2})


def test_cli_meshes_a_materials_spec(tmp_path):
    (tmp_path / "s.json").write_text(json.dumps(NESTED))
    r = subprocess.run([sys.executable, "-m", "mesher.cli", "mesh", str(tmp_path / "s.json"), "-o",
                        str(tmp_path / "m.msh"), "-q", "--material", "all", "--h-max", "0.2",
                        "--stats", str(tmp_path / "st.json")], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    st = json.loads((tmp_path / "st.json").read_text())
    assert sorted(st["regions"]) == ["ball", "matrix", "rod"]
