"""Faults against real processes: a private redis-server, real worker processes
(worker.supervisor) running fixture jobs that die, hang or get their worker killed."""
from __future__ import annotations

import json
import os
import signal
import time

import httpx2
import psutil
import pytest
import redis

from tests.ops.conftest import KEYS, SPHERE, TINY

from tests.support.procs import RedisServer
from jobs.reaper import ReaperThread
from tests.ops.procs import error_class, start_worker, record, submit_fixture, wait_for, wait_status

J = "tests.ops.jobs."


@pytest.fixture
def conn(redis_server):
    return redis.Redis.from_url(redis_server.url)


def test_abort_in_work_horse_fails_crash_and_worker_goes_on(conn, workers, api):
    w = workers("w-abort")
    submit_fixture(conn, "j-abort", J + "abort_job")
    # then a normal job, submitted by a client and meshed by the core
    with httpx2.Client(base_url=api().url, timeout=20,
                      headers={"Authorization": f"Bearer {KEYS['ops']}"}) as client:
        r = client.post("/v1/jobs", json={"csg": SPHERE, "options": TINY})
        assert r.status_code == 202, r.text
        normal = r.json()["id"]
        rec = wait_status(conn, "j-abort", "failed", 30)
        assert error_class(rec) == "crash"
        assert "SIGABRT" in json.loads(rec["error"])["detail"]
        after = wait_status(conn, normal, "succeeded", 30)
        assert after["worker"] == rec["worker"] == "w-abort" and w.alive()
        assert client.get(f"/v1/jobs/{normal}/stats").json()["n_tets"] > 0

    # JSON logs: every line is one object; the lines about a job carry its id
    entries = [json.loads(line) for line in w.log_lines()]
    assert any(e["job_id"] == "j-abort" and "fixture job started" in e["message"] for e in entries)
    assert any(e["job_id"] == "j-abort" and "signal 6" in e["message"] for e in entries)
    for e in entries:
        if normal in e["message"]:
            assert e["job_id"] == normal, e


def test_kill9_of_a_worker_mid_job(conn, workers):
    a, b = workers("w-a"), workers("w-b")
    wait_for(lambda: conn.scard("rq:workers:bccmesh") == 2, 20, "two workers registered")
    submit_fixture(conn, "j-kill", J + "sleep_job", 2)
    rec = wait_status(conn, "j-kill", "running", 20)
    victim = {"w-a": a, "w-b": b}[rec["worker"]]
    horses = victim.horse_pids()
    os.kill(victim.pid, signal.SIGKILL)
    victim.proc.wait()
    t0 = time.monotonic()
    # the horse dies with its worker: the job never runs twice at once
    wait_for(lambda: not any(psutil.pid_exists(p) and psutil.Process(p).status() != "zombie"
                             for p in horses), 10, "the orphaned horse to die")
    rec = wait_status(conn, "j-kill", ("succeeded", "failed"), 90)
    print(f"killed worker's job ended {rec['status']} after {time.monotonic() - t0:.1f} s")
    if rec["status"] == "succeeded":
        assert rec["worker"] != victim.name and rec["runs"] == "2" and rec["losses"] == "1"
    else:
        assert error_class(rec) == "lost"
    time.sleep(2)
    assert record(conn, "j-kill")["status"] == rec["status"], "never running after that"


def test_twice_lost_fails_lost(redis_server, conn, workers):
    # No worker outlives the job here: the reaper runs where the API runs it, beside them.
    api_side = ReaperThread(lambda: redis.Redis.from_url(redis_server.url), interval_s=1,
                            lost_after_s=4)
    api_side.start()
    try:
        submit_fixture(conn, "j-cursed", J + "sleep_job", 30)
        for i in range(2):
            w = workers(f"w-doomed{i}")
            rec = wait_status(conn, "j-cursed", "running", 30)
            assert rec["worker"] == w.name
            os.kill(w.pid, signal.SIGKILL)
            w.proc.wait()
            if i == 0:
                wait_status(conn, "j-cursed", "queued", 30)
        rec = wait_status(conn, "j-cursed", "failed", 30)
        assert error_class(rec) == "lost" and rec["runs"] == "2"
        assert conn.llen("rq:queue:bccmesh") == 0
    finally:
        api_side.stop()


def test_a_second_loss_is_lost_within_40_s_after_the_first_runs_record_expired(conn, workers,
                                                                             api):
    """RQ's record of a run (``rq:execution:JOB:RUN``) expires about 60 s after its worker's
    last beat, while the job's list of runs still names it: a reaper that asks RQ for the
    job's runs then fails. Here the first run's record is expired by hand as those 60 s would
    (a real Redis, one key's TTL cut short). The reaper runs in the API process, as no worker
    outlives its job; the other job, lost once at the same time, is requeued meanwhile."""
    api()
    submit_fixture(conn, "j-twice", J + "sleep_job", 60)
    w = workers("w-first")
    wait_status(conn, "j-twice", "running", 30)
    first_runs = [m.decode() for m in conn.zrange("rq:executions:j-twice", 0, -1)]
    assert first_runs, "RQ keeps a record of the run"
    os.kill(w.pid, signal.SIGKILL)
    w.proc.wait()
    wait_status(conn, "j-twice", "queued", 40)

    submit_fixture(conn, "j-once", J + "sleep_job", 60)
    a, b = workers("w-second"), workers("w-third")
    wait_for(lambda: record(conn, "j-twice").get("status") == "running"
             and record(conn, "j-once").get("status") == "running", 30, "both jobs running")
    for run in first_runs:
        conn.pexpire(f"rq:execution:j-twice:{run}", 1)
    for victim in (a, b):
        os.kill(victim.pid, signal.SIGKILL)
        victim.proc.wait()
    t0 = time.monotonic()
    rec = wait_status(conn, "j-twice", "failed", 40)
    print(f"second loss failed lost after {time.monotonic() - t0:.1f} s")
    assert error_class(rec) == "lost" and rec["losses"] == "1" and rec["runs"] == "2"
    other = wait_status(conn, "j-once", "queued", 40 - (time.monotonic() - t0))
    assert other["losses"] == "1"


def test_sigterm_mid_job_lets_it_finish(conn, workers):
    w = workers("w-term")
    submit_fixture(conn, "j-term", J + "sleep_job", 2)
    wait_status(conn, "j-term", "running", 20)
    w.proc.send_signal(signal.SIGTERM)
    rec = wait_status(conn, "j-term", "succeeded", 30)
    assert w.proc.wait(20) == 0 and rec["runs"] == "1"


def test_sigterm_past_the_grace_hands_the_job_back(conn, workers):
    w = workers("w-leaving", BCCMESH_SHUTDOWN_GRACE_S="1")
    submit_fixture(conn, "j-handback", J + "sleep_job", 20)
    wait_status(conn, "j-handback", "running", 20)
    w.proc.send_signal(signal.SIGTERM)
    assert w.proc.wait(20) == 0
    rec = record(conn, "j-handback")
    assert rec["status"] == "queued" and rec.get("losses", "0") == "0"
    assert conn.lrange("rq:queue:bccmesh", 0, -1) == [b"j-handback"]


def test_job_over_its_time_limit_fails_timeout(conn, workers):
    workers("w-clock")
    submit_fixture(conn, "j-slow", J + "busy_job", 30, timeout=2)
    submit_fixture(conn, "j-deaf", J + "deaf_job", 30, timeout=2)
    rec = wait_status(conn, "j-slow", "failed", 30)
    assert error_class(rec) == "timeout"
    rec = wait_status(conn, "j-deaf", "failed", 30)
    assert error_class(rec) == "timeout"


def test_worker_survives_a_redis_restart(workdir):
    """On a unix socket this time (as `bccmesh serve` runs its private Redis)."""
    redis_server = RedisServer(workdir / "unix-redis", unix_socket=True).start()
    conn = redis.Redis.from_url(redis_server.url)
    w = start_worker(redis_server.url, workdir, "w-patient")
    try:
        _survive_restart(redis_server, conn, w)
    finally:
        w.stop()
        redis_server.stop()


def _survive_restart(redis_server, conn, w):
    wait_for(lambda: conn.scard("rq:workers:bccmesh") == 1, 20, "worker registered")
    submit_fixture(conn, "j-before", J + "sleep_job", 0.1)
    wait_status(conn, "j-before", "succeeded", 20)
    # Redis goes away while the worker watches a running job, not only while it waits on the
    # queue: the worker's own calls (heartbeats, its state) then fail outside RQ's retry loop,
    # and the worker must come back under its name, which Redis' append-only file still holds
    submit_fixture(conn, "j-during", J + "sleep_job", 3)
    wait_status(conn, "j-during", "running", 20)
    time.sleep(1.5)  # past the first heartbeat
    redis_server.stop()
    time.sleep(3)
    redis_server.start()
    conn = redis.Redis.from_url(redis_server.url)
    assert record(conn, "j-before")["status"] == "succeeded", "the append-only file kept it"
    submit_fixture(conn, "j-afterwards", J + "sleep_job", 0.1)
    wait_status(conn, "j-afterwards", "succeeded", 60)
    wait_status(conn, "j-during", "succeeded", 60)
    assert w.alive()
    assert conn.smembers("rq:workers:bccmesh") == {b"rq:worker:w-patient"}


def test_named_workers_survive_a_redis_kill9_and_the_queue_drains(redis_server, workers):
    conn = redis.Redis.from_url(redis_server.url)
    ws = [workers("w1"), workers("w2")]
    wait_for(lambda: conn.scard("rq:workers:bccmesh") == 2, 20, "two workers registered")
    ids = [f"j-drain{i:02d}" for i in range(12)]
    for job_id in ids:
        submit_fixture(conn, job_id, J + "sleep_job", 1.5)
    wait_for(lambda: sum(record(conn, j).get("status") == "running" for j in ids) == 2, 30,
             "both workers busy")
    time.sleep(1.2)  # the workers are watching their horses (heartbeats) when Redis dies
    redis_server.kill()
    time.sleep(2)
    redis_server.start()  # the same folder: the append-only file
    conn = redis.Redis.from_url(redis_server.url)
    wait_for(lambda: all(record(conn, j).get("status") == "succeeded" for j in ids), 120,
             "the queue to drain: " + str({j: record(conn, j).get("status") for j in ids}))
    assert conn.llen("rq:queue:bccmesh") == 0
    assert all(w.alive() for w in ws), [w.log_lines()[-5:] for w in ws if not w.alive()]
    assert conn.smembers("rq:workers:bccmesh") == {b"rq:worker:w1", b"rq:worker:w2"}


def test_a_killed_named_worker_restarts_under_its_name(conn, workers):
    first = workers("w-phoenix")
    wait_for(lambda: conn.sismember("rq:workers:bccmesh", "rq:worker:w-phoenix"), 20,
             "the worker registered")
    os.kill(first.pid, signal.SIGKILL)
    first.proc.wait()
    # its registration (no death written, TTL 2 min) is still there when it is started again
    assert conn.exists("rq:worker:w-phoenix") and not conn.hexists("rq:worker:w-phoenix", "death")
    again = workers("w-phoenix")
    submit_fixture(conn, "j-phoenix", J + "sleep_job", 0.1)
    rec = wait_status(conn, "j-phoenix", "succeeded", 30)
    assert rec["worker"] == "w-phoenix" and again.alive()
    assert conn.hget("rq:worker:w-phoenix", "pid") == str(again.pid).encode()


def test_a_live_workers_name_is_not_taken(conn, workers):
    holder = workers("w-taken")
    wait_for(lambda: conn.sismember("rq:workers:bccmesh", "rq:worker:w-taken"), 20,
             "the worker registered")
    twin = workers("w-taken")
    assert twin.proc.wait(30) == 2
    assert any("a live worker is named 'w-taken' already" in line for line in twin.log_lines())
    assert not any("Traceback" in line for line in twin.log_lines())
    submit_fixture(conn, "j-holder", J + "sleep_job", 0.1)
    rec = wait_status(conn, "j-holder", "succeeded", 30)
    assert rec["worker"] == "w-taken" and holder.alive()
    assert conn.hget("rq:worker:w-taken", "pid") == str(holder.pid).encode()
