"""Many clients at once against a real uvicorn + Redis (no worker: jobs stay queued): the
per-owner limit holds for concurrent uploads, and one large submission does not stall the
others."""
from __future__ import annotations

import concurrent.futures as cf
import io
import threading
import time

import httpx2
import numpy as np

from tests.service.common import KEYS

from tests.service.conftest import ROOMY_LIMIT as LIMIT


def _client(api, owner: str) -> httpx2.Client:
    return httpx2.Client(base_url=api.url, headers={"Authorization": f"Bearer {KEYS[owner]}"},
                         timeout=60)


def test_concurrent_uploads_of_one_owner_get_exactly_the_limit(roomy):
    """50 uploads of one owner at once, limit 8: exactly 8 are queued, 42 are 429; the slots
    are reserved before the bodies are read (a count made before reading lets all 50 pass)."""
    buf = io.BytesIO()
    np.save(buf, np.zeros((24, 24, 24), bool))  # a mask: no inside rule needed
    volume = buf.getvalue()
    n = 50
    start = threading.Barrier(n)

    def upload(i: int) -> httpx2.Response:
        with _client(roomy, "erin") as c:
            start.wait()
            return c.post("/v1/jobs", files={"volume": (f"v{i}.npy", volume),
                                             "options": (None, '{"h_max": 4}')})

    with cf.ThreadPoolExecutor(n) as pool:
        answers = list(pool.map(upload, range(n)))
    codes = sorted(r.status_code for r in answers)
    assert codes.count(202) == LIMIT and codes.count(429) == n - LIMIT, codes
    with _client(roomy, "erin") as c:
        listed = c.get("/v1/jobs", params={"limit": 100}).json()
        assert listed["total"] == LIMIT
        # the slots are free again once the jobs are gone
        for r in answers:
            if r.status_code == 202:
                assert c.delete(f"/v1/jobs/{r.json()['id']}").status_code == 200
        again = c.post("/v1/jobs", files={"volume": ("v.npy", volume)})
        assert again.status_code == 202, again.text
        c.delete(f"/v1/jobs/{again.json()['id']}")


def _sphere_pack_body(n: int) -> bytes:
    """A JSON submission of n spheres (the documented maximum is 10^6: 32 MB) with a max_tets
    far below what it would give, so that it ends in a 413 after being read and parsed."""
    centers = b"[" + b"[0.1234567,0.2345678,0.3456789]," * (n - 1) + b"[0.5,0.5,0.5]]"
    return (b'{"csg": {"box": {"min": [0, 0, 0], "max": [1, 1, 1]}, "shape": {"spheres": '
            b'{"centers": ' + centers + b', "radii": 0.0001}}}, "options": {"max_tets": 1000}}')


def test_healthz_answers_while_a_32mb_body_is_parsed(roomy):
    """While one client's 32 MB submission is read, parsed and validated, /healthz (polled
    every 20 ms on another connection) answers within 100 ms every time."""
    body = _sphere_pack_body(10 ** 6)
    assert len(body) > 31_000_000
    done = threading.Event()
    latencies: list[float] = []

    def poll():
        with httpx2.Client(base_url=roomy.url, timeout=30) as h:
            h.get("/healthz")
            while not done.is_set():
                t0 = time.perf_counter()
                assert h.get("/healthz").status_code == 200
                latencies.append(time.perf_counter() - t0)
                time.sleep(0.02)

    poller = threading.Thread(target=poll)
    poller.start()
    try:
        with _client(roomy, "carol") as c:
            t0 = time.perf_counter()
            r = c.post("/v1/jobs", content=body, headers={"content-type": "application/json"})
            took = time.perf_counter() - t0
    finally:
        done.set()
        poller.join()
    assert r.status_code == 413 and r.json()["limit"] == "max_tets", r.text
    worst = max(latencies)
    print(f"\nsubmission {took:.2f} s, {len(latencies)} health probes, worst "
          f"{1000 * worst:.0f} ms, median {1000 * sorted(latencies)[len(latencies) // 2]:.0f} ms")
    assert len(latencies) >= 10, "the submission was too quick to show anything"
    assert worst < 0.1, f"/healthz took {1000 * worst:.0f} ms while the body was parsed"
