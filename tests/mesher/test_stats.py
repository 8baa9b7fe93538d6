"""Statistics JSON (docs/design.md §4): validates against openapi/stats.schema.json;
its figures equal those tests/tools/meshcheck.py measures on the written file; patch areas
and volumes are exact on the unit box; `bccmesh stats` reads any mesh file."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import jsonschema
import numpy as np
import pytest

from mesher import compute_stats, write_mesh
from mesher.options import MeshOptions
from mesher.stats import read_mesh
from test_writers_meshes import box_mesh
from tests.support.meshfiles import assert_stats_equal_meshcheck, load_meshcheck

ROOT = Path(__file__).resolve().parents[2]
SCHEMA = json.loads((ROOT / "openapi" / "stats.schema.json").read_text())
BCCMESH = [sys.executable, "-m", "mesher.cli"]


meshcheck = load_meshcheck()


def _validate(stats: dict) -> None:
    jsonschema.Draft202012Validator.check_schema(SCHEMA)
    jsonschema.validate(json.loads(json.dumps(stats)), SCHEMA)  # what a JSON reader sees


@pytest.fixture(scope="module")
def distorted():
    """A box mesh with its interior nodes moved (boundary kept), so that q, angles and D vary."""
    m = box_mesh(4, split_x=0.5)
    rng = np.random.default_rng(7)
    inner = np.all((m.points > 1e-9) & (m.points < 1 - 1e-9), axis=1) & (np.abs(m.points[:, 0] - 0.5) > 1e-9)
    m.points[inner] += rng.uniform(-0.06, 0.06, size=(int(inner.sum()), 3))
    return m


def test_unit_box_patch_areas_and_volumes_are_exact():
    s = compute_stats(box_mesh(3))
    _validate(s)
    assert s["n_tets"] == 6 * 27 and s["n_nodes"] == 64
    assert s["volume"] == pytest.approx(1.0, abs=1e-12)
    assert s["volume_fraction"] == pytest.approx(1.0, abs=1e-12)
    for name in ("xmin", "xmax", "ymin", "ymax", "zmin", "zmax"):
        assert s["patches"][name]["area"] == pytest.approx(1.0, abs=1e-12)
        assert s["patches"][name]["n_faces"] == 2 * 9
    assert s["patches"]["interface"] == {"id": 0, "n_faces": 0, "area": 0.0}
    assert s["validity"] == {"inverted": 0, "zero_volume": 0}


def test_two_regions_add_up_and_share_the_interface():
    s = compute_stats(box_mesh(4, split_x=0.5))
    _validate(s)
    assert set(s["regions"]) == {"solid", "fluid"}
    assert s["regions"]["solid"]["volume"] == pytest.approx(0.5, abs=1e-12)
    assert s["regions"]["solid"]["volume"] + s["regions"]["fluid"]["volume"] == pytest.approx(1.0, abs=1e-12)
    assert s["regions"]["solid"]["n_tets"] + s["regions"]["fluid"]["n_tets"] == s["n_tets"]
    assert s["patches"]["interface"]["area"] == pytest.approx(1.0, abs=1e-12)


def test_agrees_with_the_mesh(distorted):
    m = distorted
    s = compute_stats(m, MeshOptions(h_max=0.5))
    _validate(s)
    q = meshcheck.tet_metrics(m.points, m.tets)[0]
    assert s["n_tets"] == len(m.tets) == s["table_iii"]["n_tet"]
    assert s["quality"]["mean"] == pytest.approx(float(q.mean()), rel=1e-12)
    assert s["table_iii"]["mean_q"] == s["quality"]["mean"]
    assert s["options"]["h_max"] == 0.5
    assert sum(s["quality"]["histogram"]["counts"]) == s["n_tets"]
    assert sum(s["diameter"]["histogram"]["counts"]) == s["n_tets"]
    assert sum(s["dihedral_deg"]["histogram"]["counts"]) == 6 * s["n_tets"]
    assert s["peak_memory_bytes"] > 0


@pytest.mark.parametrize("suffix", [".msh", ".msh22", ".vtu"])
def test_figures_equal_meshcheck_on_the_written_file(tmp_path, distorted, suffix):
    (path, *_) = write_mesh(distorted, tmp_path / f"m{suffix}")
    s = compute_stats(read_mesh(path))
    _validate(s)
    import meshio

    r = meshio.read(str(path), file_format="gmsh" if suffix == ".msh22" else None)
    tets = np.concatenate([c.data for c in r.cells if c.type == "tetra"])
    mc = meshcheck.check(r.points, tets)
    assert_stats_equal_meshcheck(s, mc)
    # regions and patches come back by name with the same figures
    ours = compute_stats(distorted)
    assert {k: v["n_tets"] for k, v in s["regions"].items()} == {k: v["n_tets"] for k, v in ours["regions"].items()}
    for name, p in ours["patches"].items():
        if p["n_faces"]:
            assert s["patches"][name]["area"] == pytest.approx(p["area"], rel=1e-12)


def test_stats_command_prints_json_and_plots(tmp_path, distorted):
    (path,) = write_mesh(distorted, tmp_path / "m.msh")
    png = tmp_path / "h.png"
    r = subprocess.run(BCCMESH + ["stats", str(path), "--plot", str(png)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    _validate(s)
    assert s["n_tets"] == distorted.n_tets
    assert s["quality"]["mean"] == pytest.approx(compute_stats(distorted)["quality"]["mean"], rel=1e-12)
    data = png.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000


def test_stats_command_bad_file_is_one_line(tmp_path, capsys):
    from mesher.cli import main

    bad = tmp_path / "bad.msh"
    bad.write_text("not a mesh\n")
    r = subprocess.run(BCCMESH + ["stats", str(bad)], capture_output=True, text=True, timeout=60)
    results = [(bad, r.returncode, r.stderr)]
    for path in (tmp_path / "missing.vtu", tmp_path / "bad.vtu"):
        path.write_text("<VTKFile") if path.name == "bad.vtu" else None
        capsys.readouterr()
        code = main(["stats", str(path)])
        results.append((path, code, capsys.readouterr().err))
    for path, code, err in results:
        assert code == 2
        assert "Traceback" not in err
        assert len(err.strip().splitlines()) == 1, err
        assert err.startswith("bccmesh: error: ") and path.name in err


def test_core_figures_equal_the_per_tet_measures_for_any_thread_count(distorted):
    """_core.mesh_stats (one pass, no per-tet arrays) against numpy on _core_testing.tet_metrics'
    per-tet arrays: histograms and order statistics exactly, sums to rounding; the same result
    on 1, 2 and 3 threads. Many tets so that the work is split into several blocks."""
    from mesher import _core, _core_testing

    base = box_mesh(24, split_x=0.5)
    rng = np.random.default_rng(3)
    pts = base.points.copy()
    inner = np.all((pts > 1e-9) & (pts < 1 - 1e-9), axis=1) & (np.abs(pts[:, 0] - 0.5) > 1e-9)
    pts[inner] += rng.uniform(-0.006, 0.006, size=(int(inner.sum()), 3))  # a sixth of a cell
    tets, region = base.tets, base.region
    n = len(tets)
    assert n > 3 * (1 << 14)
    ranks = [0, 17, (n - 1) // 2, n // 2, n - 1]
    q_edges = list(np.linspace(0.0, 1.0, 21))
    runs = [_core.mesh_stats(pts, tets, region, base.faces, base.face_patch, q_edges, 36, 20, ranks, t)
            for t in (1, 2, 3)]
    assert runs[0] == runs[1] == runs[2]
    s = runs[0]
    m = _core_testing.tet_metrics(pts, tets, 36, 1)
    q, d = m["q"], m["diameter"]
    assert s["q_at_ranks"] == [float(x) for x in np.sort(q)[ranks]]
    assert s["q_counts"] == np.histogram(q, q_edges)[0].tolist()
    assert s["dihedral_counts"] == m["dihedral_counts"].tolist()
    d_edges = np.linspace(d.min(), d.max(), 21)
    assert s["diameter_edges"] == d_edges.tolist()
    assert s["diameter_counts"] == np.histogram(d, d_edges)[0].tolist()
    assert (s["q_min"], s["diameter_min"], s["diameter_max"]) == (q.min(), d.min(), d.max())
    assert (s["dihedral_min"], s["dihedral_max"]) == (m["dihedral_min"].min(), m["dihedral_max"].max())
    assert s["volume"] == pytest.approx(1.0, rel=1e-13)
    assert s["q_sum"] == pytest.approx(q.sum(), rel=1e-13)
    for rid in (0, 1):
        sel = region == rid
        g = s["regions"][rid]
        assert g["n_tets"] == int(sel.sum())
        assert g["volume"] == pytest.approx(0.5, rel=1e-13)
        assert g["q_sum"] == pytest.approx(q[sel].sum(), rel=1e-13)
        assert g["diameter_sum"] == pytest.approx(d[sel].sum(), rel=1e-13)
    assert (s["inverted"], s["zero_volume"]) == (0, 0)
    assert {s["patches"][p]["n_faces"] for p in range(1, 7)} == {2 * 24 * 24}
    for p in range(1, 7):
        assert s["patches"][p]["area"] == pytest.approx(1.0, rel=1e-13)


def test_core_rejects_bad_node_ids(distorted):
    from mesher import _core

    m = distorted
    bad = m.tets.copy()
    bad[3, 2] = len(m.points)
    with pytest.raises(_core.CoreInputError, match="node id"):
        _core.mesh_stats(m.points, bad, m.region, m.faces, m.face_patch, [0.0, 1.0])
    bad_faces = m.faces.copy()
    bad_faces[0, 0] = -1
    with pytest.raises(_core.CoreInputError, match="faces: a node id"):
        _core.mesh_stats(m.points, m.tets, m.region, bad_faces, m.face_patch, [0.0, 1.0])


def test_pieces_per_region_count_face_connected_pieces():
    """Two disjoint balls and the fluid around them (material both): the solid region is two
    pieces, the fluid one; the smallest solid piece is the smaller ball (its tets and volume)."""
    import mesher
    from mesher.domain import CsgDomain

    spec = {"box": {"min": [0, 0, 0], "max": [1, 1, 1]},
            "shape": {"union": [{"sphere": {"center": [0.3, 0.5, 0.5], "radius": 0.2}},
                                {"sphere": {"center": [0.75, 0.5, 0.5], "radius": 0.1}}]}}
    mesh = mesher.generate(CsgDomain(spec), {"material": "both", "threads": 1})
    s = compute_stats(mesh)
    _validate(s)
    by_id = {r["id"]: r for r in s["regions"].values()}
    solid, fluid = by_id[0]["pieces"], by_id[1]["pieces"]
    assert solid["count"] == 2 and fluid["count"] == 1
    small = mesh.region == 0
    small &= mesh.points[mesh.tets[:, 0], 0] > 0.55
    assert solid["smallest_tets"] == int(small.sum())
    assert solid["smallest_volume"] == pytest.approx(4 / 3 * np.pi * 0.1 ** 3, rel=0.03)
    assert fluid["smallest_tets"] == int((mesh.region == 1).sum())


def test_keep_largest_leaves_one_piece_per_region():
    """keep_largest on the mesh: the small ball goes (material inside), or joins the fluid
    (material both: the box stays filled, the fluid one piece, the mesh valid)."""
    import mesher
    from mesher.domain import CsgDomain
    from meshcheck_helpers import check_mesh, mesh_volume

    spec = {"box": {"min": [0, 0, 0], "max": [1, 1, 1]},
            "shape": {"union": [{"sphere": {"center": [0.3, 0.5, 0.5], "radius": 0.2}},
                                {"sphere": {"center": [0.75, 0.5, 0.5], "radius": 0.1}}]}}
    for material in ("inside", "both"):
        mesh = mesher.generate(CsgDomain(spec), {"material": material, "keep_largest": True,
                                                 "threads": 1})
        s = compute_stats(mesh)
        assert all(r["pieces"]["count"] == 1 for r in s["regions"].values())
        d = {k: getattr(mesh, k) for k in ("points", "tets", "region", "faces", "face_patch",
                                           "face_region")}
        check_mesh(d, box=((0, 0, 0), (1, 1, 1)))
        assert mesh_volume(d, 0) == pytest.approx(4 / 3 * np.pi * 0.2 ** 3, rel=0.01)
        assert mesh.info["pieces_removed"][0] == 1
        if material == "both":
            assert mesh_volume(d) == pytest.approx(1.0, abs=1e-9)
