"""The CLI end to end: `bccmesh serve` (its own private redis-server, uvicorn, one worker) and
`bccmesh submit` as a CI script runs it; `bccmesh keys add`."""
from __future__ import annotations

import hashlib
import io
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx2
import meshio
import numpy as np
import pytest

from tests.service.common import SMALL, SPHERE
from tests.support.procs import ROOT, clean_env, free_port

BCCMESH = str(Path(sys.executable).with_name("bccmesh"))


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    base = tmp_path_factory.mktemp("serve")
    port = free_port()
    env = clean_env({"storage_dir": base / "storage", "progress_interval_s": 0.05})
    log = open(base / "serve.log", "wb")
    proc = subprocess.Popen([BCCMESH, "serve", "--port", str(port), "--workers", "1",
                             "--log-level", "warning"], env=env, cwd=base, stdout=log,
                            stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 40
    while True:
        try:
            if httpx2.get(url + "/readyz", timeout=1).status_code == 200:
                break
        except httpx2.HTTPError:
            pass
        assert proc.poll() is None, (base / "serve.log").read_text()[-3000:]
        assert time.monotonic() < deadline, "bccmesh serve did not get ready"
        time.sleep(0.1)
    yield url, base, env
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(20)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
    log.close()


def _submit(env, url, *args, cwd):
    return subprocess.run([BCCMESH, "submit", *args, "--server", url], env=env, cwd=cwd,
                          capture_output=True, text=True, timeout=120)


def test_serve_starts_a_private_redis_with_aof(served):
    url, base, _env = served
    rdir = base / "storage" / "redis"
    assert oct((rdir / "redis.conf").stat().st_mode & 0o777) == "0o600"
    # append-only file on, under the storage folder
    assert any(p.name.startswith("appendonly") for p in rdir.iterdir())
    assert httpx2.get(url + "/readyz").json()["checks"] == {"redis": True, "storage": True}


def test_serve_without_host_binds_loopback_only(served):
    """No keys file, no --host: the service runs open, for one local user, so it listens on
    127.0.0.1 only."""
    import psutil

    url, _base, _env = served
    port = int(url.rsplit(":", 1)[1])
    listening = [c.laddr.ip for c in psutil.net_connections("inet")
                 if c.status == psutil.CONN_LISTEN and c.laddr.port == port]
    assert listening == ["127.0.0.1"]
    # and it is open: a request without a key is answered
    assert httpx2.get(url + "/v1/jobs").status_code == 200


def test_submit_wait_writes_a_valid_mesh(served, tmp_path):
    url, _base, env = served
    spec = tmp_path / "sphere.json"
    spec.write_text(json.dumps(SPHERE))
    out = tmp_path / "out.msh"
    r = _submit(env, url, "sphere.json", "--wait", "-o", "out.msh", "--h-max", "0.25",
                "--h-min", "0.1", "--stats", "stats.json", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    m = meshio.read(out)
    stats = json.loads((tmp_path / "stats.json").read_text())
    tets = sum(len(b.data) for b in m.cells if b.type == "tetra")
    assert tets == stats["n_tets"] > 0 and len(m.points) == stats["n_nodes"]
    # the mesh fills the sphere: volume 4/3 pi 0.3^3 within the discretisation error
    assert stats["volume"] == pytest.approx(4 / 3 * np.pi * 0.3 ** 3, rel=0.1)
    job_id = r.stdout.strip().splitlines()[-1]
    assert httpx2.get(f"{url}/v1/jobs/{job_id}").json()["options"]["h_max"] == 0.25


def test_submit_with_an_idempotency_key_twice_is_one_job(served, tmp_path):
    """A CI retry: the same upload with the same key, sent twice (each time with another
    multipart boundary), succeeds both times and names the same job."""
    url, _base, env = served
    np.save(tmp_path / "grain.npy", np.pad(np.ones((6, 6, 6), bool), 3))  # a mask: no rule needed
    args = ("grain.npy", "--idempotency-key", "ci-build-4711", "--h-max", "2", "-q")
    first = _submit(env, url, *args, cwd=tmp_path)
    second = _submit(env, url, *args, cwd=tmp_path)
    assert first.returncode == 0 and second.returncode == 0, (first.stderr, second.stderr)
    job_id = first.stdout.strip()
    assert len(job_id) == 32 and second.stdout.strip() == job_id
    listed = [j["id"] for j in httpx2.get(f"{url}/v1/jobs", params={"limit": 100}).json()["items"]]
    assert listed.count(job_id) == 1


def test_submit_downloads_the_foam_case_as_a_zip_in_ascii(served, tmp_path):
    import zipfile

    url, _base, env = served
    (tmp_path / "sphere.json").write_text(json.dumps(SPHERE))
    r = _submit(env, url, "sphere.json", "-o", "case.zip", "--format", "foam", "--ascii",
                "--h-max", "0.25", "--h-min", "0.1", "-q", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    with zipfile.ZipFile(tmp_path / "case.zip") as z:
        assert b"format      ascii;" in z.read("mesh/constant/polyMesh/points")
        assert "mesh/constant/polyMesh/boundary" in z.namelist()


def test_submit_of_a_failing_job_exits_nonzero_with_the_detail(served, tmp_path):
    url, _base, env = served
    buf = io.BytesIO()
    np.save(buf, np.zeros((16, 16, 16), np.uint8))
    (tmp_path / "blank.npy").write_bytes(buf.getvalue())
    r = _submit(env, url, "blank.npy", "--threshold", "1", "--phase", "above", "--wait",
                "-o", "x.msh", cwd=tmp_path)
    assert r.returncode == 1
    assert "failed" in r.stderr and "the mesh is empty" in r.stderr
    assert "Traceback" not in r.stderr and not (tmp_path / "x.msh").exists()
    # refused at once by the API: the problem's detail, non-zero
    (tmp_path / "bad.json").write_text(json.dumps({"box": SPHERE["box"],
                                                   "shape": {"sphere": {"center": [0, 0, 0],
                                                                        "radius": -1}}}))
    r = _submit(env, url, "bad.json", "--wait", cwd=tmp_path)
    assert r.returncode == 1 and "csg.shape.sphere.radius" in r.stderr and "422" in r.stderr


def test_keys_add_prints_a_key_and_stores_its_hash(tmp_path):
    f = tmp_path / "keys.txt"
    r = subprocess.run([BCCMESH, "keys", "add", "erin", "--file", str(f)], capture_output=True,
                       text=True, env=clean_env(), timeout=60)
    assert r.returncode == 0, r.stderr
    key = r.stdout.strip()
    assert f.read_text() == f"erin:{hashlib.sha256(key.encode()).hexdigest()}\n"
    assert key not in f.read_text()
    assert oct(f.stat().st_mode & 0o777) == "0o600"
    r = subprocess.run([BCCMESH, "keys", "add", "bad:name", "--file", str(f)], capture_output=True,
                       text=True, env=clean_env(), timeout=60)
    assert r.returncode != 0 and "owner" in r.stderr


def test_submit_asks_for_the_format_it_downloads(served, tmp_path):
    """`-o` with `--format foam` makes the job write foam (a zip of the case) and nothing else of
    the mesh formats; a volume upload names its format the same way (`-o scan.inp`)."""
    import zipfile

    url, base, env = served
    (tmp_path / "sphere.json").write_text(json.dumps(SPHERE))
    r = _submit(env, url, "sphere.json", "-o", "case.zip", "--format", "foam", "--h-max", "0.25",
                "--h-min", "0.1", "-q", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    job_id = r.stdout.split()[-1]
    assert "mesh/constant/polyMesh/faces" in zipfile.ZipFile(tmp_path / "case.zip").namelist()
    folder = base / "storage" / "jobs" / job_id
    assert sorted(p.name for p in folder.iterdir()) == ["input.json", "mesh-foam.zip",
                                                        "preview.bin", "stats.json"]
    buf = io.BytesIO()
    np.save(buf, np.pad(np.ones((6, 6, 6), bool), 3))
    (tmp_path / "cube.npy").write_bytes(buf.getvalue())
    r = _submit(env, url, "cube.npy", "-o", "scan.inp", "--h-max", "4", "-q", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "scan.inp").read_bytes().startswith(b"*")
    folder = base / "storage" / "jobs" / r.stdout.split()[-1]
    assert sorted(p.name for p in folder.iterdir()) == ["input.npy", "mesh.inp", "preview.bin",
                                                        "stats.json"]


def test_submit_vtu_downloads_the_patches_beside_it(served, tmp_path):
    url, _base, env = served
    (tmp_path / "sphere.json").write_text(json.dumps(SPHERE))
    r = _submit(env, url, "sphere.json", "-o", "out.vtu", "--stats", "s.json", "--h-max", "0.25",
                "--h-min", "0.1", "-q", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.vtu", "out_patches.vtu", "s.json",
                                                          "sphere.json"]
    stats = json.loads((tmp_path / "s.json").read_text())
    vol, patches = meshio.read(tmp_path / "out.vtu"), meshio.read(tmp_path / "out_patches.vtu")
    assert sum(len(b.data) for b in vol.cells if b.type == "tetra") == stats["n_tets"]
    tris = sum(len(b.data) for b in patches.cells if b.type == "triangle")
    assert tris == sum(p["n_faces"] for p in stats["patches"].values()) > 0
    # the command line and the API take the same format names
    r = _submit(env, url, "sphere.json", "-o", "p.vtu", "--format", "vtu_patches", "--h-max",
                "0.25", "--h-min", "0.1", "-q", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    alone = meshio.read(tmp_path / "p.vtu")
    assert {b.type for b in alone.cells} == {"triangle"}
    assert sum(len(b.data) for b in alone.cells) == tris
    assert not (tmp_path / "p_patches.vtu").exists()
