"""Jobs end to end: real uvicorn, real redis-server, a real RQ worker running the mesher."""
from __future__ import annotations

import io
import json
import time

import numpy as np

import meshio
import pytest

from tests.service.common import KEYS, SMALL, SPHERE

KEY_OF_ALICE = KEYS["alice"]

FINAL = ("succeeded", "failed", "canceled")


def wait_final(c, job_id: str, limit_s: float = 60) -> dict:
    deadline = time.monotonic() + limit_s
    while True:
        r = c.get(f"/v1/jobs/{job_id}")
        assert r.status_code == 200, r.text
        job = r.json()
        if job["status"] in FINAL:
            assert "Retry-After" not in r.headers
            return job
        assert int(r.headers["Retry-After"]) >= 1
        assert time.monotonic() < deadline, f"job still {job['status']}: {job}"
        time.sleep(0.1)


def n_tets(mesh) -> int:
    return sum(len(b.data) for b in mesh.cells if b.type == "tetra")


def check_downloads(c, stack, job: dict, tmp_path) -> None:
    stats = job["stats"]
    assert stats and stats["n_tets"] > 0
    r = c.get(f"/v1/jobs/{job['id']}/stats")
    assert r.status_code == 200 and r.json() == stats
    for fmt, ext in (("msh", "msh"), ("vtu", "vtu"), ("msh22", "msh")):
        r = c.get(f"/v1/jobs/{job['id']}/mesh", params={"format": fmt})
        assert r.status_code == 200, r.text
        p = tmp_path / f"{job['id']}-{fmt}.{ext}"
        p.write_bytes(r.content)
        m = meshio.read(p)
        assert n_tets(m) == stats["n_tets"], fmt
        assert len(m.points) == stats["n_nodes"], fmt


def test_csg_job_succeeds_and_downloads(stack, tmp_path):
    with stack.client("alice") as c:
        r = c.post("/v1/jobs", json={"csg": SPHERE, "options": SMALL})
        assert r.status_code == 202, r.text
        job = r.json()
        assert r.headers["Location"] == f"/v1/jobs/{job['id']}"
        assert job["status"] in ("queued", "running") and job["input"]["kind"] == "csg"
        # while not succeeded: 409
        early = c.get(f"/v1/jobs/{job['id']}/mesh")
        assert early.status_code in (409, 200)
        job = wait_final(c, job["id"])
        assert job["status"] == "succeeded", job
        assert job["started_at"] and job["finished_at"] and job["attempts"] == 1
        check_downloads(c, stack, job, tmp_path)

        # Range and ETag on downloads
        url = f"/v1/jobs/{job['id']}/mesh?format=msh"
        full = c.get(url)
        part = c.get(url, headers={"Range": "bytes=10-99"})
        assert part.status_code == 206 and part.content == full.content[10:100]
        assert part.headers["content-range"] == f"bytes 10-99/{len(full.content)}"
        etag = full.headers["etag"]
        assert c.get(url, headers={"If-None-Match": etag}).status_code == 304
        assert c.get(url, headers={"Range": f"bytes={len(full.content) + 5}-"}).status_code == 416

        listed = c.get("/v1/jobs").json()
        assert listed["items"][0]["id"] == job["id"]  # newest first


def test_volume_upload_succeeds(stack, ct_dir, tmp_path):
    src = ct_dir / "berea_128.tif"
    opts = {"threshold": 128, "phase": "below", "spacing": [1.0, 1.0, 1.0], "h_max": 16,
            "h_min": 8}
    with stack.client("alice") as c, open(src, "rb") as f:
        r = c.post("/v1/jobs", files={"volume": ("berea_128.tif", f, "image/tiff"),
                                      "options": (None, json.dumps(opts), "application/json")})
        assert r.status_code == 202, r.text
        assert r.json()["input"] == {"kind": "volume", "name": "berea_128.tif"}
        job = wait_final(c, r.json()["id"], 90)
        assert job["status"] == "succeeded", job
        assert job["options"]["threshold"] == 128 and job["options"]["spacing"] == [1.0, 1.0, 1.0]
        check_downloads(c, stack, job, tmp_path)
        # the scan was read whole by the worker: the mesh spans the 128^3 voxel box
        assert job["stats"]["n_tets"] > 1000
        stored = stack.storage / "jobs" / job["id"] / "input.tif"
        assert stored.read_bytes() == src.read_bytes()


def test_progress_cancel_and_next_job(stack):
    """A larger job is seen running with 0 < fraction < 1; DELETE cancels it within 5 s, its
    files go, and the worker takes the next job."""
    big = {"h_max": 0.1, "h_min": 0.01}  # about 0.8 M tets, a second of meshing: seen mid-way
    with stack.client("alice") as c:
        job = c.post("/v1/jobs", json={"csg": SPHERE, "options": big}).json()
        seen = None
        deadline = time.monotonic() + 60
        while seen is None:
            j = c.get(f"/v1/jobs/{job['id']}").json()
            assert j["status"] in ("queued", "running"), j
            if j["status"] == "running" and 0 < j["progress"]["fraction"] < 1:
                seen = j
            assert time.monotonic() < deadline, j
            time.sleep(0.05)
        folder = stack.storage / "jobs" / job["id"]
        assert folder.is_dir()
        r = c.delete(f"/v1/jobs/{job['id']}")
        assert r.status_code == 200 and r.json()["status"] == "canceled"
        t0 = time.monotonic()
        j = wait_final(c, job["id"], 5)
        assert j["status"] == "canceled" and j["error"]["error_class"] == "canceled"
        assert not folder.exists()
        # the same worker takes the next job and completes it
        nxt = c.post("/v1/jobs", json={"csg": SPHERE, "options": SMALL}).json()
        done = wait_final(c, nxt["id"], 60)
        assert done["status"] == "succeeded", done
        assert not folder.exists()
        # the canceled job's horse is gone: the worker is idle again, nothing is running
        r = stack.redis.client()
        assert r.hget(f"bccmesh:job:{job['id']}", "status") == "canceled"


def test_two_owners_do_not_see_each_other(stack):
    with stack.client("alice") as a, stack.client("bob") as b:
        job = a.post("/v1/jobs", json={"csg": SPHERE, "options": SMALL}).json()
        for path in ("", "/mesh", "/stats"):
            r = b.get(f"/v1/jobs/{job['id']}{path}")
            assert r.status_code == 404 and r.json()["status"] == 404
        assert b.delete(f"/v1/jobs/{job['id']}").status_code == 404
        assert job["id"] not in [j["id"] for j in b.get("/v1/jobs").json()["items"]]
        assert job["id"] in [j["id"] for j in a.get("/v1/jobs", params={"limit": 100}).json()["items"]]
        assert wait_final(a, job["id"])["status"] == "succeeded"
    with stack.client(None) as anon:
        assert anon.get(f"/v1/jobs/{job['id']}").status_code == 401
    import httpx2
    r = httpx2.get(f"{stack.url}/v1/jobs/{job['id']}", headers={"Authorization": "Bearer nope"})
    assert r.status_code == 401 and r.headers["content-type"].startswith("application/problem+json")


def blank_npy() -> bytes:
    """A valid volume in which no voxel is inside: the API accepts it (header), the worker's
    meshing finds the mesh empty."""
    buf = io.BytesIO()
    np.save(buf, np.zeros((16, 16, 16), np.uint8))
    return buf.getvalue()


def test_failed_jobs_carry_an_input_problem(stack):
    away = {"box": {"min": [0, 0, 0], "max": [1, 1, 1]},
            "shape": {"sphere": {"center": [5, 5, 5], "radius": 0.5}}}
    with stack.client("alice") as c:
        trunc = c.post("/v1/jobs", files={"volume": ("blank.npy", blank_npy()),
                                          "options": (None, '{"threshold": 1, "phase": "above"}')})
        assert trunc.status_code == 202, trunc.text
        # valid grammar, but nothing of the shape lies in the box: an empty mesh
        job = c.post("/v1/jobs", json={"csg": away, "options": SMALL}).json()
        job = wait_final(c, job["id"])
        assert job["status"] == "failed", job
        assert job["error"]["error_class"] == "input" and "empty" in job["error"]["detail"]
        t = wait_final(c, trunc.json()["id"])
        assert t["status"] == "failed" and t["error"]["error_class"] == "input"
        assert "empty" in t["error"]["detail"] and "/" not in t["error"]["detail"]
        assert c.delete(f"/v1/jobs/{t['id']}").status_code == 204
        assert c.get(f"/v1/jobs/{job['id']}/mesh").status_code == 409
        # DELETE of a finished job removes it
        assert c.delete(f"/v1/jobs/{job['id']}").status_code == 204
        assert c.get(f"/v1/jobs/{job['id']}").status_code == 404


def test_a_core_limit_keeps_its_name_in_the_problem(stack):
    """Limits the estimate lets through but the core meets: the job's problem names the core's
    limit (tests/mesher/test_limit_names.py has the same cases on the library and the CLI)."""
    bar = {"box": {"min": [0, 0, 0], "max": [1000, 1, 1]},
           "shape": {"sphere": {"center": [500, 0.5, 0.5], "radius": 0.3}}}
    cases = {"max_levels": (SPHERE, {"h_max": 0.25, "h_min": 1e-7, "h_surface": 0.25,
                                     "roughness": 1.0}, 18),
             "lattice_key_range": (bar, {"h_max": 1.0, "h_min": 1 / 1024, "h_surface": 1.0,
                                         "roughness": 1.0}, 1 << 20)}
    with stack.client("alice") as c:
        for limit, (csg, options, value) in cases.items():
            r = c.post("/v1/jobs", json={"csg": csg, "options": options})
            assert r.status_code == 202, r.text
            job = wait_final(c, r.json()["id"])
            assert job["status"] == "failed", job
            err = job["error"]
            assert err["status"] == 413 and err["error_class"] == "input", err
            assert (err["limit"], err["value"]) == (limit, value), err
            assert c.delete(f"/v1/jobs/{job['id']}").status_code == 204


def test_readyz_checks_redis_and_storage(stack):
    import httpx2
    r = httpx2.get(f"{stack.url}/readyz")
    assert r.status_code == 200 and r.json() == {"status": "ok",
                                                 "checks": {"redis": True, "storage": True}}


def test_worker_runs_only_allowed_functions(stack, tmp_path):
    """A JSON job names its function by a dotted path: the worker refuses one that is not on
    its allow-list (worker.tasks.run_job + BCCMESH_WORKER_EXTRA_TASKS) and fails the record."""
    from jobs import queue as rq_queue
    from jobs import records
    r = rq_queue.connect(stack.redis.url, socket_timeout=5)
    from tests.support.procs import ROOT
    marker = ROOT / ("d" * 32)  # what os.mkdir(job_id) would create in the worker's directory
    rec = records.JobRecord(id="d" * 32, owner="mallory", input_kind="csg")
    records.create(r, rec)
    rq_queue.enqueue(r, rec.id, timeout_s=60, result_ttl_s=60, failure_ttl_s=60,
                     function="os.mkdir")
    deadline = time.monotonic() + 30
    while records.status(r, rec.id) == "queued":
        assert time.monotonic() < deadline
        time.sleep(0.1)
    got = records.get(r, rec.id)
    assert got.status == "failed" and "not allowed" in got.error["detail"]
    assert not marker.exists()
    records.delete(r, rec.id, "mallory")


def job_folder_names(stack, job_id: str) -> list[str]:
    return sorted(p.name for p in (stack.storage / "jobs" / job_id).iterdir())


def test_default_formats_download_and_no_other_file_is_written(stack, tmp_path):
    """A job that names no formats writes the default ones and nothing else: its folder holds
    exactly msh, msh22, vtu with its boundary triangles, the statistics and the preview extract
    (no foam, fluent, inp or xdmf; none under a temporary name), and every format of its links
    downloads, the VTU's boundary triangles (vtu_patches) too."""
    import jobs.defaults as d

    with stack.client("alice") as c:
        job = wait_final(c, c.post("/v1/jobs", json={"csg": SPHERE, "options": SMALL}).json()["id"])
        assert job["status"] == "succeeded", job
        assert list(job["links"]["mesh"]) == job["formats"] == ["msh", "msh22", "vtu",
                                                                 "vtu_patches"]
        expected = sorted(["input.json", d.STATS_FILE, d.PREVIEW_FILE, "mesh.msh",
                           "mesh-msh22.msh", "mesh.vtu", "mesh_patches.vtu"])
        assert job_folder_names(stack, job["id"]) == expected
        stats = job["stats"]
        for fmt, url in job["links"]["mesh"].items():
            r = c.get(url)
            assert r.status_code == 200, (fmt, r.text)
            name = d.MESH_FILES[fmt][0]
            assert r.content == (stack.storage / "jobs" / job["id"] / name).read_bytes()
            disposition = r.headers["content-disposition"]
            assert job["id"] in disposition
            assert ("_patches.vtu" in disposition) == (fmt == "vtu_patches"), disposition
            assert job_folder_names(stack, job["id"]) == expected, fmt
        p = tmp_path / "patches.vtu"
        p.write_bytes(c.get(job["links"]["mesh"]["vtu_patches"]).content)
        m = meshio.read(p)
        tris = sum(len(b.data) for b in m.cells if b.type == "triangle")
        assert tris == sum(x["n_faces"] for x in stats["patches"].values()) > 0
        assert "patch" in m.cell_data and "interface" in m.field_data
        assert c.get(f"/v1/jobs/{job['id']}/mesh", params={"format": "stl"}).status_code == 422


def test_volume_statistics_name_the_upload_and_time_read_and_write(stack, ct_dir):
    src = ct_dir / "berea_128.tif"
    opts = {"threshold": 128, "phase": "below", "h_max": 32, "h_min": 16, "crop": [0, 48, 0, 48, 0, 48]}
    with stack.client("alice") as c, open(src, "rb") as f:
        r = c.post("/v1/jobs", files={"volume": ("my scan.tif", f, "image/tiff"),
                                      "options": (None, json.dumps(opts), "application/json")})
        assert r.status_code == 202, r.text
        job = wait_final(c, r.json()["id"], 90)
    assert job["status"] == "succeeded", job
    assert job["progress"] == {"stage": "done", "fraction": 1.0}
    s = job["stats"]
    assert s["preprocessing"]["source"] == "my scan.tif"
    assert {"read", "setup", "refine", "conform", "smooth", "write", "stats"} <= set(s["timings_s"])
    assert s["timings_s"]["read"] > 0 and s["timings_s"]["write"] > 0
    assert "input.tif" not in json.dumps(s)


def test_grey_volume_without_an_inside_rule_is_refused_at_submit(stack):
    before = set((stack.storage / "jobs").iterdir())
    with stack.client("alice") as c:
        r = c.post("/v1/jobs", files={"volume": ("grey.npy", blank_npy()),
                                      "options": (None, '{"h_max": 4}')})
        assert r.status_code == 422, r.text
        assert r.headers["content-type"].startswith("application/problem+json")
        p = r.json()
        assert p["status"] == 422 and p["field"] == "options.threshold"
        assert "grey.npy" in p["detail"] and "inside rule" in p["detail"]
        assert "storage" not in p["detail"] and "input.npy" not in p["detail"]
        # a boolean mask needs no rule; a threshold on it is refused the same way
        buf = io.BytesIO()
        np.save(buf, np.ones((8, 8, 8), bool))
        r = c.post("/v1/jobs", files={"volume": ("mask.npy", buf.getvalue()),
                                      "options": (None, '{"threshold": 0.5, "phase": "above"}')})
        assert r.status_code == 422 and r.json()["field"] == "options.threshold", r.text
    assert set((stack.storage / "jobs").iterdir()) == before  # nothing queued, nothing kept


def test_polled_reads_answer_as_the_routes_do(stack):
    """The status and the list are served before FastAPI's routing (service/routes/polling.py);
    a list query that layer does not take goes to the route: same page, and FastAPI's 422
    naming the field for invalid values. Keys, owners and ids are checked the same way."""
    import httpx2

    with stack.client("alice") as a, stack.client("bob") as b:
        job = a.post("/v1/jobs", json={"csg": SPHERE, "options": SMALL}).json()
        done = wait_final(a, job["id"])  # succeeded: the status carries the statistics
        assert done["status"] == "succeeded" and done["stats"]["n_tets"] > 0
        fast = a.get("/v1/jobs", params={"limit": 3, "offset": 0})
        routed = a.get("/v1/jobs", params={"limit": 3, "offset": 0, "unknown": "1"})
        assert fast.status_code == routed.status_code == 200
        assert fast.json() == routed.json() and fast.json()["items"][0]["id"] == job["id"]
        assert fast.headers["content-type"] == routed.headers["content-type"] == "application/json"
        for query, field in (("limit=0", "limit"), ("limit=101", "limit"), ("limit=abc", "limit"),
                             ("offset=-1", "offset"), ("limit=", "limit")):
            r = a.get(f"/v1/jobs?{query}")
            assert r.status_code == 422, (query, r.text)
            assert r.headers["content-type"].startswith("application/problem+json")
            assert r.json()["field"] == field, (query, r.json())
        for path in (f"/v1/jobs/{job['id']}", f"/v1/jobs/{job['id'][:-1]}", "/v1/jobs/x"):
            r = b.get(path)  # another owner's job, ids of the wrong length
            assert r.status_code == 404 and r.json()["status"] == 404, (path, r.text)
            assert r.headers["content-type"].startswith("application/problem+json")
    for auth in ("Basic " + KEY_OF_ALICE, "Bearer", "bearer wrong-key", KEY_OF_ALICE, ""):
        for path in (f"/v1/jobs/{job['id']}", "/v1/jobs"):
            r = httpx2.get(stack.url + path, headers={"Authorization": auth} if auth else {})
            assert r.status_code == 401, (auth, path, r.text)
            assert r.headers["content-type"].startswith("application/problem+json")
    r = httpx2.get(stack.url + f"/v1/jobs/{job['id']}",
                   headers={"Authorization": "bearer " + KEY_OF_ALICE})  # the scheme's case
    assert r.status_code == 200 and r.json()["id"] == job["id"]
