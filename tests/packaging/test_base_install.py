"""`pip install bccmesh` without extras: the mesher library and its CLI alone. A fresh virtual
environment gets the project (compiled from this checkout, versions from requirements.lock),
meshes a real scan with `bccmesh mesh`, and has no server stack importable."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import venv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SERVER_STACK = ("fastapi", "uvicorn", "redis", "rq", "prometheus_client", "pydantic_settings")


def _run(cmd: list[str], **kw) -> None:
    r = subprocess.run(cmd, capture_output=True, text=True, **kw)
    assert r.returncode == 0, f"{cmd[:4]} failed:\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"


@pytest.fixture(scope="module")
def base_env(tmp_path_factory) -> Path:
    wheels = tmp_path_factory.mktemp("wheels")
    # the wheel as the Dockerfile makes it: the checkout's build tree, so the compiled core is
    # reused rather than built again
    _run([sys.executable, "-m", "pip", "wheel", "-q", "--no-build-isolation", "--no-deps",
          "-w", str(wheels), str(ROOT)])
    (wheel,) = wheels.glob("bccmesh-*.whl")
    env_dir = tmp_path_factory.mktemp("base-venv")
    venv.create(env_dir, with_pip=True)
    _run([str(env_dir / "bin" / "python"), "-m", "pip", "install", "-q",
          "-c", str(ROOT / "requirements.lock"), str(wheel)])
    return env_dir


@pytest.mark.slow
def test_base_install_meshes_a_scan_without_the_server_stack(base_env, tmp_path):
    py, cli = base_env / "bin" / "python", base_env / "bin" / "bccmesh"
    probe = ("import importlib.util, json; print(json.dumps({m: importlib.util.find_spec(m) "
             f"is not None for m in {SERVER_STACK!r}}}))")
    found = json.loads(subprocess.run([str(py), "-c", probe], check=True, capture_output=True,
                                      text=True, cwd=tmp_path).stdout)
    assert not any(found.values()), f"server packages in a base install: {found}"

    out = tmp_path / "berea.vtu"
    r = subprocess.run([str(cli), "mesh", str(ROOT / "tests/data/ct/berea_128.tif"),
                        "--threshold", "127", "--phase", "below", "--crop", "0", "24", "0", "24",
                        "0", "24", "-q", "-o", str(out), "--stats", str(tmp_path / "s.json")],
                       capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert r.stderr == "", r.stderr  # no warning about the commands it cannot offer
    stats = json.loads((tmp_path / "s.json").read_text())
    assert stats["n_tets"] > 1000 and stats["validity"]["inverted"] == 0

    # a server command says which extra it needs, in one line, exit 2
    r = subprocess.run([str(cli), "serve"], capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "bccmesh[service]" in r.stderr
