"""The service under faults and load, as clients see it: a private redis-server, the API as
`bccmesh serve --workers 0` (like the compose file), real `bccmesh worker` processes, tiny CSG
jobs meshed by the real core."""
from __future__ import annotations

import concurrent.futures as cf
import time

import httpx2

from tests.ops.conftest import KEYS, SPHERE, TINY
from tests.ops.procs import record, wait_for

AUTH = {"Authorization": f"Bearer {KEYS['ops']}"}
FINAL = ("succeeded", "failed", "canceled")


def _client(api, timeout=20.0) -> httpx2.Client:
    # the timeout is the "never a hang" bound: a request that hangs fails the test
    return httpx2.Client(base_url=api.url, headers=AUTH, timeout=timeout)


def _assert_503_problem(resp: httpx2.Response) -> None:
    assert resp.status_code == 503, (resp.status_code, resp.text)
    assert resp.headers["content-type"].startswith("application/problem+json")
    body = resp.json()
    assert body["status"] == 503 and body["detail"]
    assert "Traceback" not in resp.text


def test_redis_restart_queued_job_survives_and_api_answers_503(redis_server, api, workers):
    a = api()
    with _client(a) as c:
        r = c.post("/v1/jobs", json={"csg": SPHERE, "options": TINY})
        assert r.status_code == 202, r.text
        job_id = r.json()["id"]
        assert c.get(f"/v1/jobs/{job_id}").json()["status"] == "queued"

        redis_server.stop()  # no worker yet: the job waits in the queue (and the AOF)
        _assert_503_problem(c.get(f"/v1/jobs/{job_id}"))
        _assert_503_problem(c.get("/v1/jobs"))
        _assert_503_problem(c.post("/v1/jobs", json={"csg": SPHERE, "options": TINY}))
        ready = c.get("/readyz")
        assert ready.status_code == 503 and ready.json()["checks"]["redis"] is False
        assert c.get("/healthz").status_code == 200
        scrape = c.get("/metrics")
        assert scrape.status_code == 200 and "bccmesh_redis_up 0.0" in scrape.text

        w = workers("w-restart")  # starts while Redis is away: it must keep trying
        time.sleep(2)
        assert w.alive()
        redis_server.start()  # same folder, same append-only file

        done = wait_for(lambda: (j := c.get(f"/v1/jobs/{job_id}")).status_code == 200
                        and j.json()["status"] in FINAL and j.json(), 60, "the queued job to end")
        assert done["status"] == "succeeded", done
        assert c.get("/readyz").status_code == 200
        stats = c.get(f"/v1/jobs/{job_id}/stats").json()
        assert stats["n_tets"] > 0
    assert any('"job_id": "%s"' % job_id in line for line in w.log_lines())


def test_200_jobs_from_8_clients_on_2_workers(redis_server, api, workers):
    # default loss detection: on a loaded machine a 4 s silence is no proof of a dead worker
    slow_reaper = {"BCCMESH_LOST_AFTER_S": "30", "BCCMESH_REAPER_INTERVAL_S": "10"}
    a = api(BCCMESH_MAX_ACTIVE_JOBS_PER_OWNER="1000", **slow_reaper)
    workers("w-1", **slow_reaper), workers("w-2", **slow_reaper)
    n_clients, per_client = 8, 25

    def client_run(k: int) -> list[dict]:
        with _client(a, timeout=30) as c:
            ids = []
            for i in range(per_client):
                r = c.post("/v1/jobs", json={"csg": SPHERE, "options": TINY})
                assert r.status_code == 202, r.text
                ids.append(r.json()["id"])
            out = []
            for job_id in ids:
                while True:
                    j = c.get(f"/v1/jobs/{job_id}").json()
                    if j["status"] in FINAL:
                        out.append(j)
                        break
                    time.sleep(0.5)
            return out

    t0 = time.monotonic()
    with cf.ThreadPoolExecutor(n_clients) as pool:
        jobs = [j for part in pool.map(client_run, range(n_clients)) for j in part]
    elapsed = time.monotonic() - t0
    n = n_clients * per_client
    print(f"\n{n} jobs, {n_clients} clients, 2 workers: {elapsed:.1f} s, "
          f"{n / elapsed:.1f} jobs/s")

    assert len(jobs) == n and len({j["id"] for j in jobs}) == n, "none lost, none merged"
    assert [j["id"] for j in jobs if j["status"] != "succeeded"] == []
    conn = redis_server.client()
    runs = [int(record(conn, j["id"])["attempts"]) for j in jobs]
    assert runs == [1] * n, "every job ran exactly once"
    assert conn.llen("rq:queue:bccmesh") == 0

    # the metrics tell the same story
    with _client(a) as c:
        text = c.get("/metrics").text
    assert f'bccmesh_jobs{{state="succeeded"}} {float(n)}' in text
    assert f'bccmesh_jobs_finished_total{{error_class="",state="succeeded"}} {float(n)}' in text
    assert f'bccmesh_mesh_tets_count {float(n)}' in text
    assert 'bccmesh_job_duration_seconds_count{state="succeeded"} %s' % float(n) in text
    posts = 'bccmesh_http_requests_total{method="POST",route="/v1/jobs",status="202"}'
    assert f"{posts} {float(n)}" in text
    assert 'route="/v1/jobs/{job_id}",status="200"' in text
    assert "bccmesh_queue_length 0.0" in text and "bccmesh_workers 2.0" in text
