"""The reaper against a real Redis and real RQ: records of jobs whose worker went silent are
queued once more, then failed with error_class lost; live and finished jobs are left alone."""
from __future__ import annotations

import json
from datetime import datetime, timedelta, timezone

import redis
from rq import Queue
from rq.job import Job
from rq.serializers import JSONSerializer

from jobs import reaper


def _record(conn, job_id, *, status, heartbeat_age_s=None, losses=0):
    now = datetime.now(timezone.utc)
    rec = {"id": job_id, "owner": "alice", "status": status, "attempts": 1, "losses": losses,
           "created_at": reaper.isoformat(now - timedelta(minutes=5)), "input_kind": "csg"}
    if status == "running":
        rec["started_at"] = reaper.isoformat(now - timedelta(minutes=4))
        rec["worker"] = "gone.1234"
    if heartbeat_age_s is not None:
        rec["heartbeat_at"] = reaper.isoformat(now - timedelta(seconds=heartbeat_age_s))
    conn.hset(reaper.job_key(job_id), mapping=rec)


def _enqueue_started(conn, job_id):
    """An RQ job as a worker leaves it when it dies mid-job: dequeued, not on the queue."""
    q = Queue(reaper.QUEUE_NAME, connection=conn, serializer=JSONSerializer)
    job = q.enqueue(reaper.JOB_FUNC, job_id, job_id=job_id)
    conn.lrem(q.key, 0, job_id)
    return q, job


def test_silent_job_is_requeued_once_then_fails_lost(redis_server):
    conn = redis.Redis.from_url(redis_server.url)
    q, _ = _enqueue_started(conn, "j-silent")
    _record(conn, "j-silent", status="running", heartbeat_age_s=120)
    _record(conn, "j-alive", status="running", heartbeat_age_s=1)
    _record(conn, "j-done", status="succeeded", heartbeat_age_s=600)
    _record(conn, "j-queued", status="queued")

    report = reaper.reap(conn, lost_after_s=30)
    assert report.requeued == ["j-silent"] and report.failed == []
    rec = redis_server.client().hgetall(reaper.job_key("j-silent"))
    assert rec["status"] == "queued" and rec["losses"] == "1"
    assert "worker" not in rec and "started_at" not in rec
    assert q.get_job_ids() == ["j-silent"], "back on the RQ queue, exactly once"
    assert Job.fetch("j-silent", connection=conn, serializer=JSONSerializer).args == ["j-silent"]
    assert redis_server.client().hget(reaper.job_key("j-alive"), "status") == "running"
    assert redis_server.client().hget(reaper.job_key("j-done"), "status") == "succeeded"

    # a second sweep right away changes nothing (the job is queued, not running)
    assert reaper.reap(conn, lost_after_s=30).requeued == []
    assert q.get_job_ids() == ["j-silent"]

    # its next worker vanishes too: the second loss fails it
    conn.lrem(q.key, 0, "j-silent")
    _record(conn, "j-silent", status="running", heartbeat_age_s=45, losses=1)
    report = reaper.reap(conn, lost_after_s=30)
    assert report.failed == ["j-silent"] and report.requeued == []
    rec = redis_server.client().hgetall(reaper.job_key("j-silent"))
    assert rec["status"] == "failed" and rec["finished_at"]
    error = json.loads(rec["error"])
    assert error["error_class"] == "lost" and "vanished" in error["detail"]
    assert q.get_job_ids() == []


def test_one_reaper_at_a_time(redis_server):
    conn = redis.Redis.from_url(redis_server.url)
    _record(conn, "j-1", status="running", heartbeat_age_s=120)
    held = conn.lock(reaper.LOCK_KEY, timeout=30)
    assert held.acquire(blocking=False)
    report = reaper.reap(conn, lost_after_s=30)
    assert report.skipped_locked and report.requeued == []
    held.release()
    assert reaper.reap(conn, lost_after_s=30).requeued == ["j-1"]


def test_requeue_leaves_a_record_that_changed(redis_server):
    conn = redis.Redis.from_url(redis_server.url)
    _record(conn, "j-fin", status="succeeded", heartbeat_age_s=120)
    assert not reaper.requeue(conn, "j-fin", reason="test", count_loss=True)
    assert not reaper.fail(conn, "j-fin", "lost", "test")
    assert redis_server.client().hget(reaper.job_key("j-fin"), "status") == "succeeded"


def test_default_settings_detect_a_vanished_worker_within_60_s(monkeypatch):
    """A job whose worker vanished is noticed within 60 s at the default settings: its
    last heartbeat is at most lost_after_s old when the reaper, every reaper_interval_s, looks;
    and a live worker's heartbeat comes often enough never to look lost."""
    from jobs import defaults
    from jobs.settings import Settings

    for name in ("BCCMESH_LOST_AFTER_S", "BCCMESH_REAPER_INTERVAL_S"):
        monkeypatch.delenv(name, raising=False)
    ops = Settings()
    assert ops.lost_after_s + ops.reaper_interval_s <= 60
    assert 0 < defaults.HEARTBEAT_S <= ops.lost_after_s / 3


def _dead_run(conn, q, job_id, run_id="dead-run"):
    """What RQ leaves of a run whose worker died over a minute ago: the job's list of runs
    and the started registry still name it, its own record has expired."""
    conn.zadd(f"rq:executions:{job_id}", {run_id: 4102444800})
    conn.zadd(q.started_job_registry.key, {f"{job_id}:{run_id}": 4102444800})


def test_a_run_whose_record_expired_is_requeued_then_failed(redis_server):
    conn = redis.Redis.from_url(redis_server.url)
    q, _ = _enqueue_started(conn, "j-expired")
    _dead_run(conn, q, "j-expired")
    _record(conn, "j-expired", status="running", heartbeat_age_s=120)
    assert reaper.reap(conn, lost_after_s=30).requeued == ["j-expired"]
    assert q.get_job_ids() == ["j-expired"]
    assert conn.zcard(q.started_job_registry.key) == 0
    assert not conn.exists("rq:executions:j-expired"), "the dead runs are forgotten"

    conn.lrem(q.key, 0, "j-expired")
    _dead_run(conn, q, "j-expired", "dead-run-2")
    _record(conn, "j-expired", status="running", heartbeat_age_s=45, losses=1)
    assert reaper.reap(conn, lost_after_s=30).failed == ["j-expired"]
    assert conn.zcard(q.started_job_registry.key) == 0
    assert redis_server.client().hget(reaper.job_key("j-expired"), "status") == "failed"


def test_one_bad_record_never_stops_the_sweep(redis_server, caplog):
    conn = redis.Redis.from_url(redis_server.url)
    for i in range(5):  # whichever order SCAN gives, a bad record sits among good ones
        _record(conn, f"j-bad{i}", status="running", heartbeat_age_s=120)
        conn.hset(reaper.job_key(f"j-bad{i}"), "losses", "not a number")
        _record(conn, f"j-good{i}", status="running", heartbeat_age_s=120)
    report = reaper.reap(conn, lost_after_s=30)
    assert sorted(report.requeued) == [f"j-good{i}" for i in range(5)]
    assert sorted(report.errors) == [f"j-bad{i}" for i in range(5)]
    assert sum("could not be checked" in r.getMessage() for r in caplog.records) == 5
    assert redis_server.client().hget(reaper.job_key("j-bad0"), "status") == "running"
