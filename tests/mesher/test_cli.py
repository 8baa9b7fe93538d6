"""The bccmesh CLI (docs/design.md §5): every MeshOptions field is an option; `mesh`
writes a valid mesh and its statistics; bad input is one line on stderr, exit code 2, never a
traceback; a progress bar on a terminal, nothing on a pipe."""
from __future__ import annotations

import json
import os
import pty
import subprocess
import sys
from pathlib import Path

import jsonschema
import meshio
import numpy as np
import pytest

from mesher.cli import build_parser, options_from_args
from mesher.errors import InputError
from mesher.options import MeshOptions
from tests.support.meshfiles import MESHCHECK, assert_stats_equal_meshcheck, load_meshcheck

ROOT = Path(__file__).resolve().parents[2]
BCCMESH = [sys.executable, "-m", "mesher.cli"]
SPHERE = {"box": {"min": [0, 0, 0], "max": [1, 1, 1]},
          "shape": {"sphere": {"center": [0.5, 0.5, 0.5], "radius": 0.3}}}
FAST = ["--h-max", "0.25", "--h-min", "0.0625", "--smooth-iterations", "1"]


def run(*args, cwd=None):
    return subprocess.run(BCCMESH + [str(a) for a in args], capture_output=True, text=True,
                          timeout=120, cwd=cwd)


class _Result:
    def __init__(self, returncode, stdout, stderr):
        self.returncode, self.stdout, self.stderr = returncode, stdout, stderr


def in_process(capsys, *args):
    """main() in this process (the same code path as the script, without its start-up time)."""
    from mesher.cli import main

    capsys.readouterr()
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return _Result(code, out, err)


def assert_one_line_error(r, *words):
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("bccmesh: error: ")
    for w in words:
        assert w in lines[0], (w, lines[0])


def test_every_option_field_is_a_flag():
    parser = build_parser()
    mesh = parser._subparsers._group_actions[0].choices["mesh"]
    flags = {s for a in mesh._actions for s in a.option_strings}
    for name in MeshOptions.model_fields:
        assert "--" + name.replace("_", "-") in flags, name


def test_option_values_parse_like_the_model():
    parser = build_parser()
    a = parser.parse_args(["mesh", "in.npy", "-o", "o.msh", "--h-max", "2", "--labels", "1,3",
                           "--spacing", "0.5", "0.5", "2", "--shape", "4", "5", "6",
                           "--keep-largest", "--orientation", "rotated", "--smooth-iterations", "0",
                           "--crop", "0", "4", "0", "5", "1", "6", "--flow-axis", "z",
                           "--inlet-length", "1.5"])
    o = options_from_args(a)
    assert o == MeshOptions(h_max=2, labels=[1, 3], spacing=(0.5, 0.5, 2), shape=(4, 5, 6),
                            keep_largest=True, orientation="rotated", smooth_iterations=0,
                            crop=(0, 4, 0, 5, 1, 6), flow_axis="z", inlet_length=1.5)
    a = parser.parse_args(["mesh", "in.npy", "-o", "o.msh", "--threshold", "otsu", "--phase", "above"])
    assert options_from_args(a).threshold == "otsu"
    a = parser.parse_args(["mesh", "in.npy", "-o", "o.msh", "--threshold", "0.25", "--phase", "below",
                           "--interval", "0", "1"])
    with pytest.raises(InputError, match="at most one inside rule"):
        options_from_args(a)
    # nothing given: the model's defaults, not argparse's
    assert options_from_args(parser.parse_args(["mesh", "in.npy", "-o", "o.msh"])) == MeshOptions()


def test_mesh_sphere_writes_a_valid_mesh_and_stats(tmp_path):
    (tmp_path / "sphere.json").write_text(json.dumps(SPHERE))
    r = run("mesh", "sphere.json", "-o", "out.msh", "--stats", "s.json", *FAST, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr
    assert r.stderr == ""  # no progress bar on a pipe
    mc = load_meshcheck()
    m = meshio.read(str(tmp_path / "out.msh"))
    tets = np.concatenate([c.data for c in m.cells if c.type == "tetra"])
    rep = mc.check(m.points, tets)
    assert rep["inverted"] == rep["zero_volume"] == rep["nonmanifold_faces"] == 0
    assert rep["open_boundary_edges"] == 0 and rep["duplicate_points"] == rep["unused_points"] == 0
    assert rep["volume"] == pytest.approx(4 / 3 * np.pi * 0.3 ** 3, rel=0.03)
    s = json.loads((tmp_path / "s.json").read_text())
    jsonschema.validate(s, json.loads((ROOT / "openapi" / "stats.schema.json").read_text()))
    assert s["n_tets"] == rep["n_tets"] and s["n_nodes"] == rep["n_points"]
    assert s["quality"]["mean"] == pytest.approx(rep["q_mean"], rel=1e-12)
    assert s["options"]["h_max"] == 0.25 and s["options"]["smooth_iterations"] == 1
    assert {"refine", "conform", "smooth", "write"} <= set(s["timings_s"])
    assert s["preprocessing"]["input_kind"] == "csg"
    assert s["patches"]["interface"]["area"] == pytest.approx(rep["boundary_area"], rel=1e-12)
    assert m.field_data["inside"][1] == 3 and m.field_data["interface"][1] == 2
    assert "out.msh" in r.stdout and f"{rep['n_tets']} tets" in r.stdout
    # every figure of the statistics the CLI wrote equals what the shared ruler, run as a
    # script, measures on the written file
    mc_run = subprocess.run([sys.executable, str(MESHCHECK), str(tmp_path / "out.msh"), "--json"],
                            capture_output=True, text=True, timeout=60)
    assert mc_run.returncode == 0, mc_run.stderr
    ruler = json.loads(mc_run.stdout)
    assert_stats_equal_meshcheck(s, ruler)
    area = sum(p["area"] for p in s["patches"].values())
    assert area == pytest.approx(ruler["boundary_area"], rel=1e-9)


def test_format_option_and_vtu(tmp_path, capsys):
    (tmp_path / "sphere.json").write_text(json.dumps(SPHERE))
    r = in_process(capsys, "mesh", tmp_path / "sphere.json", "-o", tmp_path / "out.data", "--format", "vtu", "-q", *FAST)
    assert r.returncode == 0, r.stderr
    m = meshio.read(str(tmp_path / "out.data"), file_format="vtu")
    assert "region" in m.cell_data and "quality" in m.cell_data
    assert (tmp_path / "out_patches.vtu").is_file()
    assert r.stdout == ""


def test_malformed_csg_is_one_line(tmp_path, capsys):
    (tmp_path / "bad.json").write_text('{"box": {"min": [0, 0, 0], "max": [1, 1, 1]}, "shape": {"spheer": {}}}')
    assert_one_line_error(run("mesh", tmp_path / "bad.json", "-o", tmp_path / "o.msh"), "bad.json", "spheer")
    (tmp_path / "broken.json").write_text('{"box": ')
    assert_one_line_error(in_process(capsys, "mesh", tmp_path / "broken.json", "-o", tmp_path / "o.msh"),
                          "broken.json", "JSON")
    (tmp_path / "neg.json").write_text(json.dumps({**SPHERE, "shape": {"sphere": {"center": [0, 0, 0], "radius": -1}}}))
    assert_one_line_error(in_process(capsys, "mesh", tmp_path / "neg.json", "-o", tmp_path / "o.msh"),
                          "neg.json", "radius")
    assert not (tmp_path / "o.msh").exists()


def test_non_3d_npy_is_one_line(tmp_path, capsys):
    np.save(tmp_path / "four.npy", np.zeros((2, 3, 4, 5), bool))
    assert_one_line_error(run("mesh", tmp_path / "four.npy", "-o", tmp_path / "o.msh"), "four.npy", "3-D")
    np.save(tmp_path / "line.npy", np.zeros(7, bool))
    assert_one_line_error(in_process(capsys, "mesh", tmp_path / "line.npy", "-o", tmp_path / "o.msh"),
                          "line.npy", "3-D")


def test_bad_options_and_usage_are_one_line(tmp_path, capsys):
    (tmp_path / "sphere.json").write_text(json.dumps(SPHERE))
    s, o = tmp_path / "sphere.json", tmp_path / "o.msh"
    assert_one_line_error(run("mesh", s, "-o", o, "--h-max", "-1"), "--h-max")
    cases = [(["--h-max", "0.1", "--h-min", "1"], "h_min"), (["--orientation", "diagonal"], "orientation"),
             (["--bogus"], "--bogus"), (["--threshold", "high"], "threshold"), (["--max-tets", "10"], "max_tets")]
    for extra, word in cases:
        assert_one_line_error(in_process(capsys, "mesh", s, "-o", o, *extra), word)
    assert_one_line_error(in_process(capsys, "mesh", s, "-o", tmp_path / "o.stl"), "extension")
    assert_one_line_error(in_process(capsys, "mesh", tmp_path / "missing.json", "-o", o), "missing.json")
    assert_one_line_error(in_process(capsys, "mesh", s, "-o", tmp_path / "nodir" / "o.msh"), "o.msh")
    assert_one_line_error(in_process(capsys, "mesh", s, "-o", o, "--stats", tmp_path / "nodir" / "s.json"), "s.json")
    assert not o.exists()


def test_progress_bar_on_a_terminal(tmp_path):
    (tmp_path / "sphere.json").write_text(json.dumps(SPHERE))
    pid, fd = pty.fork()
    if pid == 0:  # child: stdout and stderr are the terminal
        os.chdir(tmp_path)
        env = {**os.environ, "TERM": "xterm-256color"}  # a real terminal, not a dumb one
        env.pop("NO_COLOR", None)
        os.execve(sys.executable, BCCMESH + ["mesh", "sphere.json", "-o", "out.msh", *FAST], env)
    out = b""
    while True:
        try:
            chunk = os.read(fd, 4096)
        except OSError:
            break
        if not chunk:
            break
        out += chunk
    _, status = os.waitpid(pid, 0)
    assert os.waitstatus_to_exitcode(status) == 0, out
    text = out.decode(errors="replace")
    assert "━" in text or "%" in text  # rich's bar or its percentage
    assert any(stage in text for stage in ("refine", "conform", "smooth"))


def test_plugin_subcommands_register_themselves(monkeypatch, capsys):
    import importlib.metadata

    def register(subparsers):
        p = subparsers.add_parser("hello", help="a plug-in")
        p.add_argument("--name", default="world")
        p.set_defaults(func=lambda args: print(f"hello {args.name}") or 0)

    class EP:
        name = "hello"

        def load(self):
            return register

    real = importlib.metadata.entry_points
    monkeypatch.setattr(importlib.metadata, "entry_points",
                        lambda **kw: [EP()] if kw.get("group") == "bccmesh.commands" else real(**kw))
    from mesher.cli import main

    assert main(["hello", "--name", "bcc"]) == 0
    assert capsys.readouterr().out == "hello bcc\n"
