"""Fixture jobs that misbehave on purpose (RQ's tests/fixtures.py habit). They play the part of
worker.tasks.run_job on a job record of the Redis contract: mark it running, then die, hang or
finish."""
from __future__ import annotations

import logging
import os
import time
from datetime import datetime, timezone

from rq import get_current_job

log = logging.getLogger("tests.ops.jobs")


def _now() -> str:
    return datetime.now(timezone.utc).isoformat().replace("+00:00", "Z")


def _conn():
    return get_current_job().connection


def _start(job_id: str) -> None:
    key = f"bccmesh:job:{job_id}"
    with _conn().pipeline() as pipe:  # one transaction: a test sees all of it or nothing
        pipe.hset(key, mapping={"status": "running", "started_at": _now(),
                                "worker": os.environ.get("RQ_WORKER_ID", "")})
        pipe.hincrby(key, "attempts", 1)
        pipe.hincrby(key, "runs", 1)  # the tests count how often a job really ran
        pipe.execute()
    log.info("fixture job started")


def _finish(job_id: str) -> None:
    _conn().hset(f"bccmesh:job:{job_id}", mapping={"status": "succeeded", "finished_at": _now(),
                                                    "progress_fraction": 1})
    log.info("fixture job finished")


def abort_job(job_id: str) -> None:
    """The mesher dies in the work horse (an assertion in C++ ends in abort())."""
    _start(job_id)
    os.abort()


def sleep_job(job_id: str, seconds: float) -> None:
    """A job that takes a while and then succeeds; safe to run again."""
    _start(job_id)
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        time.sleep(0.05)
    _finish(job_id)


def busy_job(job_id: str, seconds: float) -> None:
    """Like sleep_job, but spinning in Python the whole time (SIGALRM can interrupt it)."""
    _start(job_id)
    deadline = time.monotonic() + seconds
    x = 0
    while time.monotonic() < deadline:
        x += 1
    _finish(job_id)


def deaf_job(job_id: str, seconds: float) -> None:
    """Ignores SIGALRM, like a core stuck in C++ without returning to Python: only the worker
    can stop it."""
    import signal

    signal.signal(signal.SIGALRM, signal.SIG_IGN)
    sleep_job(job_id, seconds)
