"""``bccmesh worker``: one RQ worker on the ``bccmesh`` queue.

A fork-per-job work horse (``rq.Worker``) runs each job, so a crash in the C++ core (segfault,
abort, OOM kill) ends one horse and fails one job with ``error_class: crash``; the worker goes on.
The worker also beats into the record of its running job, sweeps expired jobs (retention), and
runs only job functions on an allow-list (``worker.tasks.run_job`` plus
``BCCMESH_WORKER_EXTRA_TASKS``), since a JSON job names its function by a dotted path.
"""
from __future__ import annotations

import argparse
import logging
import os
import signal
import socket
import sys
import time
from datetime import datetime, timezone

from rq import Worker, worker_registration
from rq.serializers import JSONSerializer
from rq.timeouts import JobTimeoutException

from jobs.settings import Settings, get_settings
from jobs.storage import Storage

from jobs import records
from jobs.queue import connect

log = logging.getLogger("bccmesh.worker")


def _signal_text(ret_val) -> str:
    if ret_val is not None and os.WIFSIGNALED(ret_val):
        try:
            return signal.Signals(os.WTERMSIG(ret_val)).name
        except ValueError:
            return f"signal {os.WTERMSIG(ret_val)}"
    if ret_val is not None and os.WIFEXITED(ret_val):
        return f"exit status {os.WEXITSTATUS(ret_val)}"
    return "unknown cause"


class NameTaken(Exception):
    """Another live worker holds this worker's name."""


def _parse_utc(value) -> datetime | None:
    if isinstance(value, bytes):
        value = value.decode()
    try:
        t = datetime.fromisoformat(str(value).replace("Z", "+00:00"))
    except ValueError:
        return None
    return t if t.tzinfo else t.replace(tzinfo=timezone.utc)


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process: alive
        return True
    return True


def stale_registration(fields: dict, *, hostname: str, pid: int, ttl_s: float,
                       now: datetime | None = None) -> str | None:
    """Why an RQ worker registration (the ``rq:worker:NAME`` hash, without ``death``) belongs to
    no live worker, or None when it may. A live worker renews ``last_heartbeat`` at least every
    ``ttl_s`` (RQ's worker TTL bounds its blocking dequeue); the registration of a process of
    this host is stale when that process is this one (a worker that re-registers after losing
    Redis) or no longer exists (a worker killed and started again under its name)."""
    f = {(k.decode() if isinstance(k, bytes) else k): (v.decode() if isinstance(v, bytes) else v)
         for k, v in fields.items()}
    beat = _parse_utc(f.get("last_heartbeat") or f.get("birth") or "")
    now = now or datetime.now(timezone.utc)
    if beat is None:
        return "it has no heartbeat"
    age = (now - beat).total_seconds()
    if age > ttl_s:
        return f"its last heartbeat is {age:.0f} s old"
    try:
        old_pid = int(f.get("pid") or 0)
    except ValueError:
        old_pid = 0
    if f.get("hostname") == hostname and old_pid > 0:
        if old_pid == pid:
            return "it is this process's own earlier registration"
        if not _pid_alive(old_pid):
            return f"its process {old_pid} on this host is gone"
    return None


class BccWorker(Worker):
    """rq.Worker with our job records kept in step with what happens to the work horse."""

    def __init__(self, *args, settings: Settings, **kw):
        self.settings = settings
        self.storage = Storage(settings.storage_dir)
        self._last_sweep = 0.0
        kw.setdefault("serializer", JSONSerializer)
        kw.setdefault("job_monitoring_interval", max(1, int(settings.heartbeat_s)))
        kw.setdefault("work_horse_killed_handler", self._horse_killed)
        super().__init__(*args, **kw)

    def execute_job(self, job, queue):
        self._job_t0 = time.monotonic()
        return super().execute_job(job, queue)

    # --- the worker's name --------------------------------------------------------------------
    def register_birth(self):
        """RQ refuses a name whose registration has no ``death``; a registration left by this
        worker's own dead or earlier self (a kill -9, a Redis restart that kept the key in its
        append-only file) is taken over instead. A name held by a live worker stays refused."""
        key = self.key
        fields = self.connection.hgetall(key)
        if fields and b"death" not in fields:
            why = stale_registration(fields, hostname=self.hostname or socket.gethostname(),
                                     pid=os.getpid(), ttl_s=self.worker_ttl)
            if why is None:
                f = {k.decode(): v.decode() for k, v in fields.items()}
                raise NameTaken(f"a live worker is named {self.name!r} already (pid "
                                f"{f.get('pid')} on {f.get('hostname')}, last heartbeat "
                                f"{f.get('last_heartbeat')})")
            log.warning("taking over the name %r: its registration is stale (%s)", self.name, why)
            with self.connection.pipeline() as p:
                worker_registration.unregister(self, p)
                p.delete(key)
                p.execute()
        super().register_birth()

    # --- which functions may run ------------------------------------------------------------
    def perform_job(self, job, queue) -> bool:
        if job.func_name not in self.settings.allowed_tasks:
            log.error("job %s names function %r, which is not allowed", job.id, job.func_name)
            records.transition(self.connection, job.id, records.FAILED, only_from=records.ACTIVE,
                               finished_at=records.now_iso(),
                               error=records.problem("crash", "Not allowed",
                                                     "the job's function is not allowed", 500))
            self.handle_job_failure(job, queue, exc_string="job function not allowed")
            return False
        return super().perform_job(job, queue)

    # --- failures ---------------------------------------------------------------------------
    def _horse_killed(self, job, retpid, ret_val, rusage) -> None:
        """The work horse died (signal or non-zero exit) without finishing the job."""
        timeout = job.timeout if job.timeout and job.timeout > 0 else None
        # RQ zeroes its working time before this hook: measure from our own start mark
        worked = time.monotonic() - getattr(self, "_job_t0", time.monotonic())
        if timeout is not None and worked >= timeout:
            err = records.problem("timeout", "Timed out",
                                  f"the job ran longer than its limit of {timeout} s", 504)
        else:
            err = records.problem("crash", "The mesher crashed",
                                  f"the meshing process died ({_signal_text(ret_val)}); "
                                  "the input may be too large or trigger a bug", 500)
        records.transition(self.connection, job.id, records.FAILED, only_from=records.ACTIVE,
                           finished_at=records.now_iso(), error=err)

    def handle_job_failure(self, job, queue, started_job_registry=None, exc_string=""):
        """RQ's failure path (in the horse after an exception, in the worker after a kill or a
        stop): fail our record unless it is final already; a canceled job's files go."""
        exc = sys.exc_info()[1]
        try:
            if isinstance(exc, JobTimeoutException) or "JobTimeoutException" in (exc_string or ""):
                err = records.problem("timeout", "Timed out",
                                      f"the job ran longer than its limit of {job.timeout} s", 504)
            else:
                kind = type(exc).__name__ if exc is not None else "unexpected end"
                err = records.problem("crash", "The mesher failed",
                                      f"the meshing process failed ({kind}); it has been logged", 500)
            old = records.transition(self.connection, job.id, records.FAILED,
                                     only_from=records.ACTIVE, finished_at=records.now_iso(),
                                     error=err)
            if old is None and records.status(self.connection, job.id) == records.CANCELED:
                self.storage.delete(job.id)
        except Exception:  # never let our bookkeeping break RQ's
            log.exception("could not update the record of job %s", job.id)
        return super().handle_job_failure(job, queue, started_job_registry=started_job_registry,
                                          exc_string=exc_string)

    # --- liveness and retention ---------------------------------------------------------------
    def maintain_heartbeats(self, job) -> None:
        super().maintain_heartbeats(job)
        try:
            records.heartbeat(self.connection, job.id)
        except Exception:
            log.warning("heartbeat of job %s failed", job.id)

    def run_maintenance_tasks(self):
        super().run_maintenance_tasks()
        self.sweep()

    def sweep(self, force: bool = False) -> int:
        now = time.monotonic()
        if not force and now - self._last_sweep < self.settings.retention_sweep_s:
            return 0
        self._last_sweep = now
        from .retention import sweep
        try:
            return sweep(self.connection, self.storage, self.settings.retention_hours)
        except Exception:
            log.exception("retention sweep failed")
            return 0

    def dequeue_job_and_maintain_ttl(self, *args, **kw):
        self.sweep()
        return super().dequeue_job_and_maintain_ttl(*args, **kw)


def make_worker(settings: Settings, name: str | None = None) -> BccWorker:
    if not settings.redis_url:
        raise SystemExit("bccmesh worker: BCCMESH_REDIS_URL is not set")
    r = connect(settings.redis_url, socket_timeout=None)
    return BccWorker([settings.queue_name], connection=r, name=name, settings=settings,
                     default_result_ttl=settings.result_ttl_s)


def run(args: argparse.Namespace) -> int:
    # worker.supervisor: this worker plus reconnecting, reaping, graceful SIGTERM, JSON logs
    from .supervisor import run_worker
    return run_worker(get_settings(), name=args.name, burst=args.burst, max_jobs=args.max_jobs)


def register(subparsers) -> None:
    p = subparsers.add_parser("worker", help="run one RQ worker on the bccmesh queue",
                              description="Runs one worker: each job in its own forked work horse.")
    p.add_argument("--name", default=None, help="worker name (default: host and pid)")
    p.add_argument("--burst", action="store_true", help="exit when the queue is empty")
    p.add_argument("--max-jobs", type=int, default=None, help="exit after this many jobs")
    p.set_defaults(func=run)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="bccmesh worker")
    sub = parser.add_subparsers(dest="command")
    register(sub)
    args = parser.parse_args(["worker", *(sys.argv[1:] if argv is None else argv)])
    return run(args)


if __name__ == "__main__":
    sys.exit(main())
