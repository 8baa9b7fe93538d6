"""Contracts: the checked-in OpenAPI document equals what the app serves; the service never
imports the C++ core; problem details, records, keys, estimates and retention as plain modules
(against a real Redis where Redis is involved)."""
from __future__ import annotations

import hashlib
import json
import subprocess
import sys
import time

import httpx2
import pytest

from service import auth, limits
from service.openapi_export import render
from jobs.storage import Storage
from mesher.options import MeshOptions
from tests.support.procs import ROOT
from jobs import records
from worker import retention


def test_checked_in_openapi_equals_what_the_app_serves(idle):
    checked_in = json.loads((ROOT / "openapi" / "openapi.json").read_text())
    served = httpx2.get(f"{idle.url}/openapi.json").json()
    assert checked_in == served, "openapi/openapi.json drifted: run `make openapi`"
    assert json.loads(render()) == checked_in


def test_openapi_has_stable_ids_and_both_submission_examples():
    spec = json.loads((ROOT / "openapi" / "openapi.json").read_text())
    ids = {op["operationId"] for path in spec["paths"].values() for op in path.values()}
    assert ids == {"submit_job", "list_jobs", "get_job", "download_mesh", "get_stats",
                   "delete_job", "healthz", "readyz", "get_me", "estimate_job", "get_preview"}
    body = spec["paths"]["/v1/jobs"]["post"]["requestBody"]["content"]
    assert body["application/json"]["examples"]["sphere"]["value"]["csg"]["shape"]["sphere"]
    assert "threshold" in body["multipart/form-data"]["examples"]["ct_scan"]["value"]["options"]
    for ops in spec["paths"].values():
        for op in ops.values():
            for code, resp in op["responses"].items():
                if code.startswith(("4", "5")):
                    assert "application/problem+json" in resp.get("content", {}), (op["operationId"], code)


def test_the_service_never_imports_the_core():
    code = ("import sys, service.app, service.jobs, service.routes.jobs, jobs.records, jobs.queue;"
            "from fastapi.testclient import TestClient;"
            "from jobs.settings import Settings;"
            "import tempfile;"
            "app = service.app.create_app(Settings(storage_dir=tempfile.mkdtemp()));"
            "c = TestClient(app);"
            "import mesher.csg, mesher.io;"
            "service.jobs.parse_csg({'box': {'min': [0,0,0], 'max': [1,1,1]}, 'shape': {'sphere': {'center': [0,0,0], 'radius': 1}}});"
            "print('mesher._core' in sys.modules)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT,
                       timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "False"


def test_problems_without_redis_are_503(tmp_path):
    """Redis unreachable: one handler turns redis' ConnectionError into a 503 problem."""
    from fastapi.testclient import TestClient
    from service.app import create_app
    from jobs.settings import Settings
    s = Settings(redis_url=f"unix://{tmp_path}/nothing.sock", storage_dir=tmp_path / "s")
    with TestClient(create_app(s)) as c:
        r = c.get("/v1/jobs")
        assert r.status_code == 503 and r.headers["content-type"] == "application/problem+json"
        assert int(r.headers["Retry-After"]) > 0 and "Redis" in r.json()["detail"]
        ready = c.get("/readyz")
        assert ready.status_code == 503 and ready.json()["checks"] == {"redis": False,
                                                                       "storage": True}
        assert c.get("/healthz").status_code == 200


def test_keys_file_and_constant_time_lookup(tmp_path):
    f = tmp_path / "k"
    key_a = auth.add_key(f, "alice")
    key_b = auth.add_key(f, "bob")
    ring = auth.KeyRing(f)
    assert ring.owner_of(key_a) == "alice" and ring.owner_of(key_b) == "bob"
    assert ring.owner_of("nope") is None and ring.owner_of(key_a + "x") is None
    with pytest.raises(ValueError, match="line 1"):
        auth.parse_keys("alice:not-a-hash\n")
    assert auth.parse_keys("# c\n\nx:" + hashlib.sha256(b"k").hexdigest()) == [
        ("x", hashlib.sha256(b"k").hexdigest())]


def test_records_transitions_never_undo_a_final_status(redis_proc):
    r = redis_proc.client()
    rec = records.JobRecord(id="f" * 32, owner="zoe", options={"h_max": 1.0})
    records.create(r, rec)
    assert records.count_active(r, "zoe") == 1
    assert records.transition(r, rec.id, records.RUNNING, only_from=(records.QUEUED,),
                              increment_attempts=True, worker="w1") == records.QUEUED
    assert records.set_progress(r, rec.id, "refine", 0.5) == records.RUNNING
    got = records.get(r, rec.id)
    assert (got.status, got.attempts, got.worker, got.progress_stage, got.progress_fraction) == \
        ("running", 1, "w1", "refine", 0.5)
    assert records.transition(r, rec.id, records.CANCELED, only_from=records.ACTIVE) == "running"
    # a late worker cannot bring it back or overwrite it
    assert records.transition(r, rec.id, records.SUCCEEDED, only_from=(records.RUNNING,)) is None
    assert records.set_progress(r, rec.id, "smooth", 0.9) == records.CANCELED
    assert records.get(r, rec.id).progress_stage == "refine"
    assert records.count_active(r, "zoe") == 0
    # a writer that does not keep the active set (the reaper) cannot leave a stale count
    rec2 = records.JobRecord(id="e" * 32, owner="zoe")
    records.create(r, rec2)
    r.hset(records.job_key(rec2.id), "status", "failed")
    assert records.count_active(r, "zoe") == 0
    records.delete(r, rec.id, "zoe")
    records.delete(r, rec2.id, "zoe")
    assert records.get(r, rec.id) is None


def test_retention_sweep_removes_old_jobs_and_files(redis_proc, tmp_path):
    r = redis_proc.client()
    st = Storage(tmp_path)
    st.ensure()
    old = records.JobRecord(id="a" * 32, owner="yan", status="succeeded",
                            created_at="2020-01-01T00:00:00.000000Z")
    new = records.JobRecord(id="b" * 32, owner="yan", status="succeeded")
    for rec in (old, new):
        records.create(r, rec)
        st.create_job_dir(rec.id)
        st.write_bytes(rec.id, "stats.json", b"{}")
    assert retention.sweep(r, st, retention_hours=24) == 1
    assert records.get(r, old.id) is None and not st.job_dir(old.id).exists()
    assert records.get(r, new.id) is not None and st.exists(new.id, "stats.json")
    assert [j.id for j in records.list_owner(r, "yan", 0, 10)[0]] == [new.id]
    records.delete(r, new.id, "yan")


def test_tet_estimate_follows_the_sizes():
    o = MeshOptions(h_max=0.1, h_min=0.1)
    n = limits.estimate_tets([1, 1, 1], o, voxel=None, surface_factor=1)
    assert n == 12 * 1000  # uniform BCC: 12 tets per cubic cell of edge h_max
    coarse = limits.estimate_tets([1, 1, 1], MeshOptions(h_max=0.2, h_min=0.05), voxel=None,
                                  surface_factor=1)
    fine = limits.estimate_tets([1, 1, 1], MeshOptions(h_max=0.2, h_min=0.01), voxel=None,
                                surface_factor=1)
    assert 12 * 125 < coarse < fine
    assert limits.timeout_for(10 ** 12, 3600) == 3600


def test_tet_estimate_assumes_the_sizes_the_mesher_resolves():
    """The estimate's defaults are mesher.sizing's, the ones mesher.api gives the core: an
    estimate with sizes left open equals one with the sizes the mesher resolves spelled out."""
    import numpy as np

    from mesher.api import resolve_options
    from mesher.domain import CsgDomain, VoxelDomain

    csg = CsgDomain({"box": {"min": [0, 0, 0], "max": [2, 1, 1]},
                     "shape": {"sphere": {"center": [1, 0.5, 0.5], "radius": 0.4}}})
    vol = VoxelDomain(np.zeros((8, 10, 12), bool), spacing=(0.5, 0.25, 1.0))
    for domain, extent, voxel in ((csg, [2, 1, 1], None), (vol, [6, 2.5, 8], 0.25)):
        for given in ({}, {"h_max": 0.3}, {"h_min": 0.2}, {"h_max": 0.5, "h_surface": 0.3}):
            resolved = resolve_options(domain, given)
            spelled = MeshOptions(h_max=resolved.h_max, h_min=resolved.h_min,
                                  h_surface=resolved.h_surface)
            assert (limits.estimate_tets(extent, MeshOptions(**given), voxel=voxel, surface_factor=1)
                    == limits.estimate_tets(extent, spelled, voxel=voxel, surface_factor=1)), given


def test_storage_writes_through_a_temporary_name(tmp_path):
    st = Storage(tmp_path)
    st.ensure()
    st.create_job_dir("c" * 32)
    w = st.writer("c" * 32, "mesh.msh")
    w.write(b"half")
    assert not st.exists("c" * 32, "mesh.msh")
    w.commit()
    assert st.path("c" * 32, "mesh.msh").read_bytes() == b"half"
    st.delete("c" * 32)
    with pytest.raises(FileNotFoundError):
        st.writer("c" * 32, "mesh.msh")  # a deleted job folder is never recreated
    with pytest.raises(ValueError):
        st.job_dir("../etc")


def test_progress_is_forwarded_at_most_once_per_interval(monkeypatch):
    """The worker's progress callback writes (stage, fraction) to the record at most once per
    BCCMESH_PROGRESS_INTERVAL_S within a stage, at once on a new stage, and tells the core to
    stop once the record is no longer running (a clock of our own: no timing in the test)."""
    from jobs import records
    from worker import tasks

    clock = {"t": 100.0}
    writes = []
    status = {"now": records.RUNNING}
    monkeypatch.setattr(tasks.time, "monotonic", lambda: clock["t"])
    monkeypatch.setattr(records, "set_progress",
                        lambda r, job_id, stage, fraction: writes.append((stage, fraction))
                        or status["now"])
    fwd = tasks.ProgressForwarder(None, "j", interval=0.25)
    for i in range(1000):  # the core calls back every 10 ms for 10 s of refinement
        assert fwd("refine", i / 1000) is True
        clock["t"] += 0.01
    assert 38 <= len(writes) <= 41  # 10 s / 0.25 s, and the first call
    assert all(0 <= f <= 1 for _, f in writes)
    assert fwd("conform", 0.0) is True and writes[-1] == ("conform", 0.0)  # a new stage: at once
    fwd("conform", 1.5)  # within the interval: not written
    assert writes[-1] == ("conform", 0.0)
    clock["t"] += 1
    status["now"] = records.CANCELED
    assert fwd("conform", 2.0) is False and writes[-1] == ("conform", 1.0)  # clamped
    clock["t"] += 0.01
    assert fwd("conform", 0.5) is False  # stays canceled without asking the record again
