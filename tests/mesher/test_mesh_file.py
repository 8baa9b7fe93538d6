"""mesher.pipeline.mesh_file: the one path from an input file to mesh files and statistics that
`bccmesh mesh` and the service's job function both run. Its progress reaches 1.0 in every stage,
writing and statistics included; its statistics carry the read and write timings and the name
the caller gives the input; the CLI's bar keeps the run's clock going after the first stage."""
from __future__ import annotations

import io
import json
import time
from pathlib import Path

import numpy as np
import pytest

from mesher.errors import Canceled, InputError
from mesher.pipeline import STATISTICS, WRITING, MeshOutput, mesh_file

SPHERE = {"box": {"min": [0, 0, 0], "max": [1, 1, 1]},
          "shape": {"sphere": {"center": [0.5, 0.5, 0.5], "radius": 0.3}}}
FAST = {"h_max": 0.25, "h_min": 0.0625, "smooth_iterations": 1}


@pytest.fixture()
def sphere(tmp_path) -> Path:
    p = tmp_path / "sphere.json"
    p.write_text(json.dumps(SPHERE))
    return p


def last_per_stage(seen):
    out: dict[str, float] = {}
    for stage, f in seen:
        out[stage] = f
    return out


def test_every_stage_ends_at_one_and_in_order(sphere, tmp_path):
    seen = []
    outs = [MeshOutput(tmp_path / "m.msh"), MeshOutput(tmp_path / "m.vtu"),
            MeshOutput(tmp_path / "m.msh22", "msh22")]
    run = mesh_file(sphere, outs, FAST, stats_path=tmp_path / "s.json",
                    progress=lambda s, f: seen.append((s, f)))
    stages = list(dict.fromkeys(s for s, _ in seen))
    assert stages[0] == "reading" and stages[-2:] == [WRITING, STATISTICS]
    assert {"refine", "conform", "smooth"} <= set(stages)
    last = last_per_stage(seen)
    assert last[WRITING] == 1.0 and last[STATISTICS] == 1.0 and last["reading"] == 1.0
    # a step at the end of each output, what the writer tells in between, never backwards
    writing = [f for s, f in seen if s == WRITING]
    assert writing[0] == 0.0 and writing == sorted(writing)
    assert {1 / 3, 2 / 3, 1.0} <= set(writing)
    assert run.files == [tmp_path / "m.msh", tmp_path / "m.vtu", tmp_path / "m_patches.vtu",
                         tmp_path / "m.msh22"]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        ["sphere.json", "m.msh", "m.vtu", "m_patches.vtu", "m.msh22", "s.json"])  # no temporary
    s = json.loads((tmp_path / "s.json").read_text())
    assert s == run.stats
    assert {"read", "setup", "refine", "conform", "smooth", "write", "stats"} <= set(s["timings_s"])
    assert all(v >= 0 for v in s["timings_s"].values()) and s["timings_s"]["write"] > 0
    assert s["preprocessing"]["source"] == "sphere.json"


def test_source_names_the_input_in_statistics_and_errors(tmp_path):
    p = tmp_path / "input.npy"
    a = np.zeros((12, 12, 12), np.uint8)
    a[3:9, 3:9, 3:9] = 200
    np.save(p, a)
    opts = {"threshold": 100, "phase": "above", "h_max": 4}
    run = mesh_file(p, [MeshOutput(tmp_path / "m.msh")], opts, stats_path=tmp_path / "s.json",
                    source="cube scan.npy")
    assert run.stats["preprocessing"]["source"] == "cube scan.npy"
    assert run.stats["n_tets"] > 0 and 5 ** 3 < run.stats["volume"] < 6 ** 3  # trilinear rounds the edges
    with pytest.raises(InputError) as info:
        mesh_file(p, [MeshOutput(tmp_path / "e.msh")], {**opts, "threshold": 250},
                  source="cube scan.npy")
    assert str(info.value).startswith("cube scan.npy: the mesh is empty")
    assert not (tmp_path / "e.msh").exists()


def test_cancel_while_writing_stops_before_the_statistics(sphere, tmp_path):
    def progress(stage, f):
        return not (stage == WRITING and f > 0)
    with pytest.raises(Canceled):
        mesh_file(sphere, [MeshOutput(tmp_path / "a.msh"), MeshOutput(tmp_path / "b.msh")], FAST,
                  stats_path=tmp_path / "s.json", progress=progress)
    assert (tmp_path / "a.msh").exists()
    assert not (tmp_path / "b.msh").exists() and not (tmp_path / "s.json").exists()


def test_cli_bar_reaches_100_percent_in_writing_and_statistics(sphere, tmp_path):
    """The CLI's bar, fed by mesh_file as `bccmesh mesh` feeds it: it ends at the statistics at
    100 %, and its clock still runs after the first stage reached 100 % (rich's own elapsed
    column stops there for good)."""
    from rich.console import Console

    from mesher.cli import _ProgressBar

    seen = []
    with _ProgressBar(True, console=Console(file=io.StringIO(), force_terminal=True)) as bar:
        def progress(stage, f):
            seen.append((stage, f, bar._progress.tasks[0].completed))
            return bar(stage, f)
        mesh_file(sphere, [MeshOutput(tmp_path / "m.msh")], FAST, stats_path=tmp_path / "s.json",
                  progress=progress)
        task = bar._progress.tasks[0]
        assert task.description == STATISTICS and task.completed == 1.0
        last = last_per_stage((s, f) for s, f, _ in seen)
        assert last[WRITING] == 1.0 and last[STATISTICS] == 1.0
        clock = bar._progress.columns[-1]
        before = clock.render(task).plain
        time.sleep(1.05)
        bar("smooth", 0.5)  # a later stage, after one that reached 100 %
        after = clock.render(bar._progress.tasks[0]).plain
    assert before == "0:00:00" and after == "0:00:01", (before, after)


def test_cli_statistics_carry_read_and_write_timings(sphere, tmp_path, capsys):
    from mesher.cli import main

    code = main(["mesh", str(sphere), "-o", str(tmp_path / "o.vtu"), "--stats",
                 str(tmp_path / "s.json"), "--h-max", "0.25", "--h-min", "0.0625"])
    out = capsys.readouterr().out
    assert code == 0
    s = json.loads((tmp_path / "s.json").read_text())
    assert {"read", "write", "stats"} <= set(s["timings_s"])
    assert out.startswith(f"{tmp_path / 'o.vtu'}, {tmp_path / 'o_patches.vtu'}: {s['n_tets']} tets")


def test_vtu_writing_reports_its_progress_and_a_cancel_leaves_no_file(tmp_path):
    """The VTU writer, most of the writing time of a job (13.7 s of 17.9 for Berea 128^3),
    tells how many of its bytes it has compressed; a cancel in the middle removes its
    temporary file."""
    import mesher
    from mesher.domain import CsgDomain
    from mesher.io.writers import write_mesh

    mesh = mesher.generate(CsgDomain(SPHERE), {"h_max": 0.05, "h_min": 0.02})
    assert mesh.n_tets > 100_000
    seen: list[float] = []
    files = write_mesh(mesh, tmp_path / "m.vtu", progress=seen.append)
    assert [f.name for f in files] == ["m.vtu", "m_patches.vtu"]
    assert len(seen) >= 20 and seen == sorted(seen) and 0 < seen[0] and seen[-1] <= 1.0
    assert seen[-1] > 0.9

    def cancel(f):
        if f > 0.3:
            raise Canceled("canceled")
    with pytest.raises(Canceled):
        write_mesh(mesh, tmp_path / "c.vtu", progress=cancel)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.vtu", "m_patches.vtu"]
