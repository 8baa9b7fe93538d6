"""Smoke test of the benchmark harness (not a benchmark): bench/run.py on a 12^3 blob volume with
bccmesh only, plus a two-point size sweep. Checks the table's columns and that its numbers agree
with each other and with the mesh; never asserts on time."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def bench_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    cmd = [sys.executable, str(ROOT / "bench" / "run.py"), "--only", "bccmesh", "--cases", "tiny",
           "--sweep-max-n", "16", "--out", str(out / "results"), "--cache", str(out / "cache")]
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return out / "results", json.loads((out / "results" / "bench.json").read_text())


def test_table_has_every_column(bench_run):
    results, doc = bench_run
    md = (results / "bench.md").read_text()
    for header in ("tets", "s", "runs s", "tets/s", "peak MiB", "B/tet", "q mean", "q min", "dih min °",
                   "dih max °", "vol err %", "invalid", "tets/s bcc/peer", "q mean bcc/peer", "load"):
        assert f"| {header} |" in md
    # the load of the shared machine when the run started, and the command, in both files
    assert len(doc["machine"]["load_average_at_start"]) == 3 and "load average at start" in md
    assert "bench/run.py --only bccmesh --cases tiny" in doc["command"] and doc["complete"]
    (row,) = [r for r in doc["rows"] if r["case"] == "tiny"]
    assert row["mesher"] == "bccmesh" and row["status"] == "ok", row.get("error")
    for key in ("n_tets", "seconds", "tets_per_s", "peak_mib", "bytes_per_tet", "q_mean", "q_min",
                "dihedral_min_deg", "dihedral_max_deg", "volume_error_pct", "invalid", "load_1min"):
        assert row[key] is not None, key


def test_the_clock_starts_with_no_helper_threads(bench_run):
    # the workers run with OPENBLAS_NUM_THREADS=1: numpy's and scipy's BLAS start no thread pool
    # at import, whose idle threads would spin on the cores through the first 0.1 s of the run
    _, doc = bench_run
    assert doc["settings"]["worker_env"] == {"OPENBLAS_NUM_THREADS": "1"}
    (row,) = [r for r in doc["rows"] if r["case"] == "tiny"]
    assert row["threads_at_start"] == 1


def test_numbers_are_consistent(bench_run):
    _, doc = bench_run
    (row,) = [r for r in doc["rows"] if r["case"] == "tiny"]
    assert row["n_tets"] > 0 and row["seconds"] > 0
    # a run this short is repeated (--repeat 3 by default), each in a fresh process, and the
    # fastest reported
    assert len(row["runs_s"]) == 3 and row["seconds"] == min(row["runs_s"])
    assert row["tets_per_s"] == pytest.approx(row["n_tets"] / row["seconds"], rel=1e-12)
    assert row["bytes_per_tet"] == pytest.approx((row["peak_rss"] - row["rss_start"]) / row["n_tets"])
    assert row["peak_mib"] == pytest.approx(row["peak_rss"] / 2 ** 20)
    # meshcheck's numbers: a valid mesh, q in (0, 1], dihedral angles ordered, the volume near
    # the voxel fraction of the blob (tiny volume: a coarse mesh, a few per cent at most)
    check = row["check"]
    assert check["n_tets"] == row["n_tets"]
    assert row["invalid"] == 0 and check["inverted"] == 0
    assert 0 < row["q_min"] <= row["q_mean"] <= 1
    assert 0 < row["dihedral_min_deg"] < 70.53 < row["dihedral_max_deg"] < 180
    assert row["volume_error_pct"] == pytest.approx(
        100 * (check["volume"] - doc_case_volume(doc)) / doc_case_volume(doc))
    assert abs(row["volume_error_pct"]) < 5


def doc_case_volume(doc) -> float:
    # the reference volume: voxel fraction of the pore phase x box volume, recomputed here
    import numpy as np

    arr = np.load(Path(doc["rows"][0]["case_path"]))
    return float(np.count_nonzero(arr == 1))


def test_sweep_and_plot(bench_run):
    results, doc = bench_run
    sizes = [r["n"] for r in doc["sweep"]]
    assert sizes == [12, 16]
    assert all(r["status"] == "ok" for r in doc["sweep"])
    assert doc["sweep"][1]["n_tets"] > doc["sweep"][0]["n_tets"]
    # blob12 of the sweep is the tiny case of the table (same file, same options): not run twice
    (tiny,) = [r for r in doc["rows"] if r["case"] == "tiny"]
    assert doc["sweep"][0]["same_run_as"] == "tiny in the main table"
    assert doc["sweep"][0]["n_tets"] == tiny["n_tets"] and doc["sweep"][0]["seconds"] == tiny["seconds"]
    png = (results / "scaling.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"


def test_ratios_come_from_rows_of_the_same_run():
    # ratios pair each peer row with the bccmesh row of the same case in the same list, and put
    # the speed and quality ratios on the peer's own row of the main table too
    sys.path.insert(0, str(ROOT))
    from bench.run import ratios

    def row(case, mesher, n, s, q, qmin=0.1, dmin=5.0, vol=-1.0, status="ok"):
        return {"case": case, "mesher": mesher, "status": status, "n_tets": n, "seconds": s,
                "tets_per_s": n / s, "bytes_per_tet": 100.0, "q_mean": q, "q_min": qmin,
                "dihedral_min_deg": dmin, "volume_error_pct": vol}

    rows = [row("a", "bccmesh", 1000, 0.5, 0.8, 0.3, 20.0, -0.5), row("a", "tetgen", 400, 2.0, 0.5),
            row("a", "gmsh", 100, 1.0, 0.6, status="timeout > 300 s"),
            row("b", "bccmesh", 10, 1.0, 0.9), row("b", "cgal", 10, 10.0, 0.45, vol=-3.0)]
    rat = ratios(rows)
    assert [(r["case"], r["peer"]) for r in rat] == [("a", "tetgen"), ("b", "cgal")]
    a, b = rat
    assert a["speed"] == pytest.approx(2000 / 200) and rows[1]["speed_ratio"] == a["speed"]
    assert a["q_ratio"] == pytest.approx(0.8 / 0.5) and rows[1]["q_ratio"] == a["q_ratio"]
    assert a["q_min_ratio"] == pytest.approx(3.0) and a["dihedral_min"] == pytest.approx(15.0)
    assert a["volume_error"] == pytest.approx(0.5 - 1.0)
    assert b["speed"] == pytest.approx(10.0) and b["q_ratio"] == pytest.approx(2.0)
    assert b["volume_error"] == pytest.approx(1.0 - 3.0)
    assert "speed_ratio" not in rows[2]  # a timed-out run has no ratio


def test_a_missing_peer_is_reported_not_fatal(monkeypatch):
    sys.path.insert(0, str(ROOT))
    from bench import meshers

    monkeypatch.setitem(meshers.MODULES, "ftetwild", "no_such_mesher_module")
    ok, why = meshers.installed("ftetwild")
    assert not ok and why.startswith("not installed: no_such_mesher_module")
    assert meshers.installed("bccmesh") == (True, "")


def test_render_rebuilds_the_markdown_from_the_json(bench_run, tmp_path):
    results, _ = bench_run
    copy = tmp_path / "bench.json"
    copy.write_text((results / "bench.json").read_text())
    (tmp_path / "scaling.png").write_bytes((results / "scaling.png").read_bytes())
    proc = subprocess.run([sys.executable, str(ROOT / "bench" / "run.py"), "--render", str(copy)],
                          cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert (tmp_path / "bench.md").read_text() == (results / "bench.md").read_text()
