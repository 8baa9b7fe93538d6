"""The API under hostile clients and failing parts, as `bccmesh serve --workers 0` runs it (a
private redis-server, real worker processes): a stalled Redis, a full or read-only storage (a
real tmpfs mounted for the test), half-sent requests, oversized heads, SIGTERM with an upload
in flight, and who may read /metrics."""
from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import threading
import time
from pathlib import Path

import httpx2
import pytest

from tests.ops.conftest import KEYS, SPHERE, TINY
from tests.ops.procs import error_class, wait_for, wait_status

PROBLEM = "application/problem+json"


def _client(api, timeout=20.0, key="ops") -> httpx2.Client:
    return httpx2.Client(base_url=api.url, headers={"Authorization": f"Bearer {KEYS[key]}"},
                         timeout=timeout)


def _problem(resp: httpx2.Response, status: int) -> dict:
    assert resp.status_code == status, (resp.status_code, resp.text)
    assert resp.headers["content-type"].startswith(PROBLEM)
    body = resp.json()
    assert body["status"] == status and body["detail"] and "Traceback" not in resp.text
    return body


@pytest.fixture
def small_fs(workdir):
    """Mounts a tmpfs of the given size at WORKDIR/storage (the API's and workers' storage)."""
    mounted = []

    def mount(size: str) -> Path:
        if shutil.which("mount") is None or os.geteuid() != 0:
            pytest.skip("mounting a tmpfs needs root and mount(8)")
        target = workdir / "storage"
        target.mkdir(exist_ok=True)
        run = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(target)],
                             capture_output=True, text=True)
        if run.returncode != 0:
            pytest.skip(f"cannot mount a tmpfs here: {run.stderr.strip()}")
        mounted.append(target)
        return target

    yield mount
    for target in mounted:
        subprocess.run(["umount", "-l", str(target)], check=False)


def _fill(folder: Path) -> None:
    """Writes until the file system is full."""
    with open(folder / "filler", "wb", buffering=0) as f:
        try:
            while True:
                f.write(b"\0" * 4096)
        except OSError:
            pass


def test_full_or_read_only_storage_at_submit_is_507(api, small_fs, redis_server):
    storage = small_fs("1m")
    a = api()
    conn = redis_server.client()
    _fill(storage)
    with _client(a) as c:
        body = _problem(c.post("/v1/jobs", json={"csg": SPHERE, "options": TINY}), 507)
        assert "full" in body["detail"] and int(c.post("/v1/jobs", json={"csg": SPHERE})
                                                .headers["Retry-After"]) > 0
        body = _problem(c.post("/v1/jobs", files={"volume": ("v.raw", b"\1" * (256 << 10)),
                                                  "options": (None, '{"shape": [64, 64, 64]}')}),
                        507)
        assert "full" in body["detail"] and str(storage) not in body["detail"]
        (storage / "filler").unlink()
        subprocess.run(["mount", "-o", "remount,ro", str(storage)], check=True)
        body = _problem(c.post("/v1/jobs", json={"csg": SPHERE, "options": TINY}), 507)
        assert "read-only" in body["detail"]
        assert c.get("/v1/jobs").json()["total"] == 0
    assert conn.keys("bccmesh:job:*") == []


def test_job_whose_output_does_not_fit_fails_with_error_class_storage(api, workers, small_fs,
                                                                       redis_server):
    """The input fits (a few hundred bytes) but the three mesh files of ~20 000 tets do not."""
    storage = small_fs("256k")
    a = api()
    w = workers("w-full")
    with _client(a) as c:
        r = c.post("/v1/jobs", json={"csg": SPHERE, "options": {"h_max": 0.08, "h_min": 0.04}})
        assert r.status_code == 202, r.text
        job_id = r.json()["id"]
        rec = wait_status(redis_server.client(), job_id, ("succeeded", "failed"), 90)
        assert rec["status"] == "failed" and error_class(rec) == "storage", (
            rec, w.log_lines()[-20:])
        job = c.get(f"/v1/jobs/{job_id}").json()
        assert job["error"]["status"] == 507 and "full" in job["error"]["detail"]
    left = sorted(p.name for p in (storage / "jobs" / job_id).iterdir())
    assert left == ["input.json"], left


def test_healthz_answers_while_redis_stalls(api, redis_server):
    """redis-server stopped (SIGSTOP): requests that need it wait for the 5 s socket timeout
    in the thread pool and end in 503; /healthz, which does not need it, answers at once."""
    a = api()
    with _client(a) as c:
        assert c.get("/v1/jobs").status_code == 200
    redis_server.proc.send_signal(signal.SIGSTOP)
    answers: list[int] = []

    def stuck(path: str):
        with _client(a, timeout=30) as c:
            if path == "submit":
                answers.append(c.post("/v1/jobs", json={"csg": SPHERE, "options": TINY}).status_code)
            else:
                answers.append(c.get(path).status_code)

    threads = [threading.Thread(target=stuck, args=(p,))
               for p in ("submit", "/v1/jobs", "submit", "/v1/jobs/" + "a" * 32)]
    latencies = []
    try:
        for t in threads:
            t.start()
        time.sleep(0.3)
        with httpx2.Client(base_url=a.url, timeout=30) as h:
            t_end = time.monotonic() + 6  # beyond the API's 5 s Redis socket timeout
            while time.monotonic() < t_end:
                t0 = time.perf_counter()
                assert h.get("/healthz").status_code == 200
                latencies.append(time.perf_counter() - t0)
                time.sleep(0.05)
    finally:
        redis_server.proc.send_signal(signal.SIGCONT)
        for t in threads:
            t.join()
    print(f"\n{len(latencies)} probes while Redis stalled, worst {1000 * max(latencies):.0f} ms")
    assert max(latencies) < 0.1
    assert sorted(answers) == [503] * 4, answers


def test_metrics_are_for_admins_only(api):
    a = api()
    with httpx2.Client(base_url=a.url, timeout=20) as anon:
        _problem(anon.get("/metrics"), 401)
    with _client(a, key="fuzz") as c:  # a valid key of an owner who is no admin
        _problem(c.get("/metrics"), 403)
    with _client(a) as c:  # "ops" is in BCCMESH_ADMIN_OWNERS
        r = c.get("/metrics")
        assert r.status_code == 200 and "bccmesh_jobs" in r.text


def _read_reply(s: socket.socket, deadline: float) -> bytes:
    """What the server sends until it closes, or until the (monotonic) deadline."""
    reply = b""
    try:
        while True:
            s.settimeout(max(0.01, deadline - time.monotonic()))
            more = s.recv(65536)
            if not more:
                break
            reply += more
    except (socket.timeout, ConnectionResetError):
        pass
    return reply


def test_half_sent_requests_are_dropped_with_408(api):
    """50 connections that send half a request head, one that sends a head and a tenth of its
    body: with 1 s limits each gets a 408 problem and is closed (uvicorn alone holds them)."""
    a = api(BCCMESH_HEADER_TIMEOUT_S="1", BCCMESH_BODY_IDLE_TIMEOUT_S="1")
    heads = []
    for _ in range(50):
        s = socket.create_connection(("127.0.0.1", a.port))
        s.sendall(b"GET /v1/jobs HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer ")
        heads.append(s)
    body = socket.create_connection(("127.0.0.1", a.port))
    body.sendall((f"POST /v1/jobs HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer {KEYS['ops']}\r\n"
                  "Content-Type: application/json\r\nContent-Length: 1000\r\n\r\n").encode()
                 + b'{"csg": ' + b" " * 92)
    t0 = time.monotonic()
    replies = [_read_reply(s, t0 + 10) for s in heads + [body]]
    took = time.monotonic() - t0
    for s in heads + [body]:
        s.close()
    assert took < 8, f"the held requests were dropped after {took:.1f} s"
    for reply in replies:
        assert reply.startswith(b"HTTP/1.1 408"), reply[:200]
        head, _, payload = reply.partition(b"\r\n\r\n")
        assert PROBLEM.encode() in head.lower()
        assert json.loads(payload)["status"] == 408
    # and the server still serves
    with _client(a) as c:
        assert c.get("/v1/jobs").status_code == 200


def _read_responses(s: socket.socket, n: int, deadline: float) -> list[tuple[bytes, bytes]]:
    """n responses (head, body by its Content-Length) from a kept-alive connection, and
    nothing more."""
    data, out = b"", []
    while len(out) < n:
        s.settimeout(max(0.01, deadline - time.monotonic()))
        more = s.recv(65536)
        assert more, f"closed after {len(out)} responses: {data[:200]!r}"
        data += more
        while b"\r\n\r\n" in data:
            head, _, rest = data.partition(b"\r\n\r\n")
            length = next(int(line.split(b":", 1)[1]) for line in head.split(b"\r\n")
                          if line.lower().startswith(b"content-length:"))
            if len(rest) < length:
                break
            out.append((head, rest[:length]))
            data = rest[length:]
    assert len(out) == n and data == b"", (len(out), data[:200])
    return out


def test_kept_alive_connection_is_timed_only_while_a_head_arrives(api):
    """With a 1 s head limit: a kept-alive connection idle for 1.5 s between requests is
    served again (idle is uvicorn's 5 s keep-alive's), two requests sent in one write get two
    answers, and a head begun on a kept-alive connection and never ended gets the 408."""
    a = api(BCCMESH_HEADER_TIMEOUT_S="1")
    get = (f"GET /v1/jobs HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer {KEYS['ops']}"
           "\r\n\r\n").encode()
    with socket.create_connection(("127.0.0.1", a.port)) as s:
        s.sendall(get)
        [(head, body)] = _read_responses(s, 1, time.monotonic() + 10)
        assert head.startswith(b"HTTP/1.1 200") and json.loads(body)["total"] == 0
        time.sleep(1.5)
        s.sendall(get + get)  # pipelined
        for head, body in _read_responses(s, 2, time.monotonic() + 10):
            assert head.startswith(b"HTTP/1.1 200") and json.loads(body)["total"] == 0, head
        s.sendall(b"GET /v1/jobs HTTP/1.1\r\nHost: x\r\n")
        t0 = time.monotonic()
        reply = _read_reply(s, t0 + 10)
        took = time.monotonic() - t0
    assert reply.startswith(b"HTTP/1.1 408") and 0.5 < took < 4, (reply[:200], took)
    assert json.loads(reply.partition(b"\r\n\r\n")[2])["status"] == 408


def test_oversized_header_is_431_problem_json(api):
    """A 70 KB header, sent at once and in pieces (a head complete in a read and one still
    incomplete are measured apart), is a 431 problem; a head that is not HTTP is a 400 problem
    (uvicorn: plain text)."""
    a = api()
    with socket.create_connection(("127.0.0.1", a.port)) as s:
        s.sendall(b"GET /v1/jobs HTTP/1.1\r\nHost: x\r\nX-Big: " + b"a" * (70 << 10) + b"\r\n\r\n")
        reply = _read_reply(s, time.monotonic() + 10)
    head, _, payload = reply.partition(b"\r\n\r\n")
    assert head.startswith(b"HTTP/1.1 431"), reply[:200]
    assert PROBLEM.encode() in head.lower() and json.loads(payload)["status"] == 431
    with socket.create_connection(("127.0.0.1", a.port)) as s:
        s.sendall(b"GET /v1/jobs HTTP/1.1\r\nHost: x\r\nX-Big: ")
        try:
            for _ in range(70):  # in pieces, as a slow network delivers it
                s.sendall(b"a" * 1024)
                time.sleep(0.002)
            s.sendall(b"\r\n\r\n")
        except OSError:  # the server answered and closed before the end
            pass
        reply = _read_reply(s, time.monotonic() + 10)
    head, _, payload = reply.partition(b"\r\n\r\n")
    assert head.startswith(b"HTTP/1.1 431"), reply[:200]
    assert PROBLEM.encode() in head.lower()
    assert json.loads(payload)["status"] == 431
    with socket.create_connection(("127.0.0.1", a.port)) as s:
        s.sendall(b"GET /v1/jobs HTTP/1.1\r\nHost x\r\n\r\n")  # no colon: not HTTP
        reply = _read_reply(s, time.monotonic() + 10)
    head, _, payload = reply.partition(b"\r\n\r\n")
    assert head.startswith(b"HTTP/1.1 400") and PROBLEM.encode() in head.lower(), reply[:200]
    assert json.loads(payload)["status"] == 400


def test_sigterm_with_an_upload_in_flight_ends_within_the_grace(api, redis_server):
    """An upload that keeps trickling (never idle long enough for the 408) when the API gets
    SIGTERM: the API finishes within its grace (2 s) plus start-up slack, the upload is dropped
    and leaves no job, no folder and no reserved slot."""
    a = api(BCCMESH_SHUTDOWN_GRACE_S="2")
    b = "trickleboundary"
    s = socket.create_connection(("127.0.0.1", a.port))
    s.sendall((f"POST /v1/jobs HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer {KEYS['ops']}\r\n"
               f"Content-Type: multipart/form-data; boundary={b}\r\n"
               f"Content-Length: {10 << 20}\r\n\r\n--{b}\r\nContent-Disposition: form-data; "
               'name="volume"; filename="v.raw"\r\n\r\n').encode())
    stop = threading.Event()

    def trickle():
        while not stop.is_set():
            try:
                s.sendall(b"\0" * 1024)
            except OSError:
                return
            time.sleep(0.2)

    sender = threading.Thread(target=trickle)
    sender.start()
    conn = redis_server.client()
    jobs = Path(a.env["BCCMESH_STORAGE_DIR"]) / "jobs"
    wait_for(lambda: jobs.is_dir() and any(jobs.iterdir()), 10, "the upload's job folder")
    time.sleep(0.5)
    t0 = time.monotonic()
    a.proc.send_signal(signal.SIGTERM)
    try:
        a.proc.wait(15)
    except subprocess.TimeoutExpired:
        pytest.fail("the API did not stop within 15 s of SIGTERM with an upload in flight")
    finally:
        stop.set()
        sender.join()
        s.close()
    took = time.monotonic() - t0
    print(f"\nSIGTERM to exit: {took:.1f} s")
    assert took < 2 + 5, a.log_lines()[-20:]
    assert [p for p in jobs.iterdir()] == []
    assert conn.keys("bccmesh:job:*") == [] and conn.zcard("bccmesh:owner:ops:reserved") == 0
