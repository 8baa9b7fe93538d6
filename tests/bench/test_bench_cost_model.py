"""The bench's cost model (bench/cost_model.py: core seconds = a · tets + b · interface
triangles, least squares over the run's cases) and its surface-rich generated cases: the fit
recovers known costs, refuses the cases that cannot tell tets from triangles, and runs in
bench/run.py on a tiny case set (a 12³ blob with sigma 3 voxels and a 16³ volume with sigma 1
voxel), reported in bench.json and bench.md with counts that match the mesh. Never asserts on
time."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from bench import cases, cost_model  # noqa: E402


def _row(case, tets, tris, seconds, mesher="bccmesh", status="ok"):
    return {"case": case, "mesher": mesher, "status": status, "stages": {"generate": seconds},
            "info": {"core_n_tets": tets, "core_n_interface_triangles": tris}}


def test_fit_recovers_known_costs():
    a, b = 800e-9, 2500e-9
    counts = [(1_000_000, 50_000), (400_000, 120_000), (2_000_000, 900_000)]
    rows = [_row(f"c{i}", t, s, a * t + b * s) for i, (t, s) in enumerate(counts)]
    rows.append(_row("c0", 10, 10, 1.0, mesher="tetgen"))     # peers are not fitted
    rows.append(_row("c9", 10, 10, 1.0, status="timeout"))    # nor failed runs
    m = cost_model.fit(rows)
    assert m["fitted"] and m["n_cases"] == 3
    assert m["a_ns_per_tet"] == pytest.approx(800, rel=1e-9)
    assert m["b_ns_per_triangle"] == pytest.approx(2500, rel=1e-9)
    assert m["rms_residual_pct"] == pytest.approx(0, abs=1e-9) and m["caveats"] == []
    for c, (t, s) in zip(m["cases"], counts):
        assert c["model_s"] == pytest.approx(a * t + b * s, rel=1e-9)
        assert c["surface_share"] == pytest.approx(b * s / (a * t + b * s), rel=1e-9)


def test_fit_refuses_what_it_cannot_tell_apart():
    one = cost_model.fit([_row("x", 1000, 100, 0.01)])
    assert not one["fitted"] and "needs 2" in one["why"]
    same_ratio = cost_model.fit([_row("x", 1000, 100, 0.01), _row("y", 4000, 400, 0.05)])
    assert not same_ratio["fitted"] and "same triangles per tet" in same_ratio["why"]
    lines = cost_model.render(same_ratio, lambda rows, cols: "")
    assert lines[0].startswith("Cost model of the core") and "not fitted" in lines[0]
    # two cases whose times fall with more triangles: fitted exactly, with a negative surface
    # cost, and said to be so
    odd = cost_model.fit([_row("x", 1000, 100, 0.02), _row("y", 1000, 300, 0.01)])
    assert odd["fitted"] and odd["b_ns_per_triangle"] < 0
    assert any("exactly" in c for c in odd["caveats"])
    assert any("not positive" in c for c in odd["caveats"])
    assert "Caveat: a cost is not positive" in cost_model.render(odd, lambda rows, cols: "")[0]


def test_fine_cases_are_deterministic_and_surface_rich(tmp_path):
    assert cases.fine_name("fine96s16") == (96, 1.6) and cases.fine_name("blob64") is None
    a = cases.make_case("fine16s10", tmp_path / "a")
    b = cases.make_case("fine16s10", tmp_path / "b")
    va, vb = np.load(a.path), np.load(b.path)
    np.testing.assert_array_equal(va, vb)  # the seed decides the volume
    assert va.shape == (16, 16, 16)
    assert abs(np.mean(va) - cases.FINE_POROSITY) < 0.01
    assert a.ref_volume == pytest.approx(float(np.count_nonzero(va)))
    # finer than the blobs: more pore/grain voxel faces per voxel than a sigma-3 blob
    blob = np.load(cases.make_case("tiny", tmp_path / "a").path)

    def faces_per_voxel(v):
        return sum(np.count_nonzero(np.diff(v.astype(int), axis=k)) for k in range(3)) / v.size

    assert faces_per_voxel(va) > 2 * faces_per_voxel(blob)


@pytest.fixture(scope="module")
def bench_doc(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    cmd = [sys.executable, str(ROOT / "bench" / "run.py"), "--only", "bccmesh",
           "--cases", "tiny,fine16s10", "--no-sweep", "--repeat", "1",
           "--out", str(out / "results"), "--cache", str(out / "cache")]
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return out / "results", json.loads((out / "results" / "bench.json").read_text())


def test_bench_run_reports_the_fitted_cost_model(bench_doc):
    results, doc = bench_doc
    m = doc["cost_model"]
    assert m["fitted"], m
    assert [c["case"] for c in m["cases"]] == ["tiny", "fine16s10"]
    rows = {r["case"]: r for r in doc["rows"]}
    for c in m["cases"]:
        r = rows[c["case"]]
        assert c["tets"] == r["info"]["core_n_tets"] == r["n_tets"]  # material inside: one region
        assert c["interface_triangles"] == r["info"]["core_n_interface_triangles"]
        assert c["core_s"] == r["stages"]["generate"]
        assert c["model_s"] == pytest.approx(
            (m["a_ns_per_tet"] * c["tets"] + m["b_ns_per_triangle"] * c["interface_triangles"]) * 1e-9)
    tiny, fine = m["cases"]
    assert fine["triangles_per_tet"] > tiny["triangles_per_tet"]  # the surface-rich case
    md = (results / "bench.md").read_text()
    assert "Cost model of the core" in md and "| interface triangles |" in md
    assert "ns per tet" in md and "ns per interface triangle" in md


def test_the_counts_are_the_mesh_s(bench_doc):
    """The interface triangles counted in the bench are the triangles of the mesh's
    ``interface`` patch, meshed again here from the same case."""
    import mesher
    from mesher import MeshOptions
    from mesher.io import load_domain

    _, doc = bench_doc
    (row,) = [r for r in doc["rows"] if r["case"] == "fine16s10"]
    case = cases.Case.from_json(json.loads(
        (Path(doc["rows"][0]["case_path"]).parent / "fine16s10.case.json").read_text()))
    opts = MeshOptions(**case.options)
    mesh = mesher.generate(load_domain(case.path, opts), opts)
    interface = next(i for i, n in mesh.patch_names.items() if n == "interface")
    assert row["info"]["core_n_interface_triangles"] == int(np.count_nonzero(mesh.face_patch == interface))
    assert row["info"]["core_n_tets"] == mesh.n_tets
    assert row["info"]["core_n_boundary_triangles"] == len(mesh.faces)
