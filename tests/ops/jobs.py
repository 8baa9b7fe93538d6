"""Fixture jobs that misbehave on purpose (RQ's tests/fixtures.py habit), allowed in the test
workers through BCCMESH_WORKER_EXTRA_TASKS. Each starts its record like worker.tasks.run_job
does (worker.tasks.start), then dies, hangs or finishes."""
from __future__ import annotations

import logging
import os
import signal
import time

from rq import get_current_job

from jobs import records

from worker import tasks

log = logging.getLogger("tests.ops.jobs")


def _conn():
    return get_current_job().connection


def _start(job_id: str) -> None:
    conn = _conn()
    conn.hincrby(records.job_key(job_id), "runs", 1)  # the tests count how often a job ran
    if tasks.start(conn, job_id) is None:
        raise RuntimeError(f"job {job_id} was not queued")
    log.info("fixture job started")


def _finish(job_id: str) -> None:
    records.transition(_conn(), job_id, records.SUCCEEDED, only_from=(records.RUNNING,),
                       finished_at=records.now_iso(), progress_stage="done",
                       progress_fraction=1.0)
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
    signal.signal(signal.SIGALRM, signal.SIG_IGN)
    sleep_job(job_id, seconds)


FIXTURES = ",".join(f"{__name__}.{f}" for f in ("abort_job", "sleep_job", "busy_job", "deaf_job"))
