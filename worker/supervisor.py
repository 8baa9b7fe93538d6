"""The worker process around RQ's fork-per-job work horse, made to survive faults:

* a work horse that dies (segfault, abort, OOM kill, kill -9) fails its job with
  ``error_class: crash``; one killed for running over its time limit with ``timeout``; the worker
  goes on with the next job;
* while a job runs, the worker renews the record's ``heartbeat_at`` every ``heartbeat_s``: the
  reaper (jobs.reaper) recognises a vanished worker by the silence. The horse dies with its
  worker (``PR_SET_PDEATHSIG``), so a requeued job never runs twice at once;
* SIGTERM: the worker stops taking jobs and lets the running one finish within
  ``shutdown_grace_s``; after that (or at a second SIGTERM) it stops the horse and puts the job
  back on the queue, not counted as a loss;
* Redis unreachable: the worker waits with exponential backoff and carries on when it is back,
  under its own name (its registration, kept by Redis' append-only file, is taken over); a job
  whose horse runs through a short outage goes on; past half of ``lost_after_s`` (when the
  reapers could take it for lost) the horse is stopped and the job handed back on reconnection;
* logs: JSON lines with the job id (worker.logs).
"""
from __future__ import annotations

import ctypes
import logging
import os
import signal
import time
from dataclasses import dataclass

import redis
from rq import Queue, Worker
from rq.serializers import JSONSerializer
from rq.exceptions import StopRequested

from jobs.settings import Settings, get_settings
from jobs import metrics as jobmetrics
from jobs import records
from worker import logs
from worker.cli import BccWorker, NameTaken
from jobs.reaper import (DEFAULT_INTERVAL_S, DEFAULT_LOST_AFTER_S, JOB_FUNC, ReaperThread,
                           requeue)

log = logging.getLogger("bccmesh.worker")

#: how long SIGTERM waits for the running job before handing it back to the queue (below the
#: 10 s that `docker stop` and `bccmesh serve` give a process before SIGKILL)
DEFAULT_SHUTDOWN_GRACE_S = 8.0
#: the horse gets SIGALRM at the job's timeout; if it cannot react (stuck in C++), the worker
#: kills it this much later
DEFAULT_TIMEOUT_GRACE_S = 10.0
#: RQ worker registration TTL; also bounds the blocking dequeue, hence how soon a worker notices
#: a Redis that vanished without closing the connection
DEFAULT_WORKER_TTL_S = 60
#: reconnect backoff: 0.5 s, 1 s, 2 s, ... at most this
MAX_RECONNECT_WAIT_S = 10.0

_PR_SET_PDEATHSIG = 1


def record_id_of(job) -> str:
    """Our job id: the argument of worker.tasks.run_job (the RQ job id normally equals it)."""
    if job.func_name == JOB_FUNC and job.args:
        return str(job.args[0])
    return job.id


def _die_with_parent() -> None:
    """Linux: the kernel kills this process when the worker that forked it dies."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):
        return


class _JobBindingQueue(Queue):
    """The worker logs a job's id the moment it takes it off the queue."""

    @classmethod
    def dequeue_any(cls, *args, **kwargs):
        result = super().dequeue_any(*args, **kwargs)
        if result is not None:
            logs.bind_job(record_id_of(result[0]))
        return result


def _stop_requested(worker: Worker) -> bool:
    """SIGTERM/SIGINT reached RQ's handler (idle: it raised StopRequested; busy: it set a flag)."""
    return bool(worker._stop_requested or getattr(worker, "_shutdown_requested_date", None))


class ResilientWorker(BccWorker):
    """The service's worker (records kept in step with the horse, allow-list, retention) plus:
    the horse dies with its worker, a horse deaf to SIGALRM is killed soon after its time limit,
    SIGTERM finishes or hands back the job, job ids in every log line, job metrics."""

    def __init__(self, *args, shutdown_grace_s: float = DEFAULT_SHUTDOWN_GRACE_S,
                 timeout_grace_s: float = DEFAULT_TIMEOUT_GRACE_S,
                 redis_outage_grace_s: float = DEFAULT_LOST_AFTER_S / 2, **kwargs):
        kwargs.setdefault("serializer", JSONSerializer)
        kwargs.setdefault("queue_class", _JobBindingQueue)
        super().__init__(*args, **kwargs)
        self.shutdown_grace_s = shutdown_grace_s
        self.timeout_grace_s = timeout_grace_s
        self.max_connection_wait_time = MAX_RECONNECT_WAIT_S
        self.redis_outage_grace_s = redis_outage_grace_s
        self._kill_reason: str | None = None
        self._stop_signal_at: float | None = None
        self._redis_lost_at: float | None = None
        #: the record id of a job whose horse was stopped because Redis was away: handed back to
        #: the queue by the supervisor once Redis answers again
        self.job_to_hand_back: str | None = None

    # -- the worker process ------------------------------------------------------------------

    def execute_job(self, job, queue):
        rid = record_id_of(job)
        logs.bind_job(rid)
        self._kill_reason = None
        self._redis_lost_at = None
        try:
            super().execute_job(job, queue)
        except BaseException:
            self._abandon_horse(rid)
            raise
        finally:
            self._count_finished(rid)
            logs.bind_job(None)

    def _count_finished(self, rid: str) -> None:
        try:
            rec = records.get(self.connection, rid)
            if rec is not None and rec.status in records.FINAL:
                h = rec.to_hash()
                jobmetrics.record_finished(self.connection, h, self.settings.storage_dir)
        except Exception:  # metrics never break the job's bookkeeping
            log.warning("could not count job %s in the metrics", rid, exc_info=True)

    def _abandon_horse(self, rid: str) -> None:
        """The work loop is left while a horse still runs (Redis gone mid-job): the horse is
        stopped, so that the job never runs twice at once, and the job is to be handed back."""
        pid = self._horse_pid
        if not pid:
            return
        try:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
        except (ProcessLookupError, ChildProcessError):
            pass
        self._horse_pid = 0
        self.job_to_hand_back = rid
        log.warning("work horse %s stopped: the worker lost Redis mid-job; the job goes back to "
                    "the queue once Redis answers", pid)

    def _redis_trouble(self, exc: Exception) -> None:
        """A Redis error while the horse runs: tolerated for ``redis_outage_grace_s`` (a
        restart), then raised, which stops the horse (:meth:`_abandon_horse`)."""
        now = time.monotonic()
        if self._redis_lost_at is None:
            self._redis_lost_at = now
            log.warning("Redis unreachable while a job runs (%s); the job goes on", exc)
        if now - self._redis_lost_at > self.redis_outage_grace_s:
            raise exc

    def set_current_job_working_time(self, *args, **kwargs):
        try:
            return super().set_current_job_working_time(*args, **kwargs)
        except (redis.exceptions.ConnectionError, redis.exceptions.TimeoutError) as exc:
            self._redis_trouble(exc)

    def maintain_heartbeats(self, job):
        try:
            super().maintain_heartbeats(job)
            self._redis_lost_at = None
        except (redis.exceptions.ConnectionError, redis.exceptions.TimeoutError) as exc:
            self._redis_trouble(exc)
        if self._kill_reason is not None:
            return
        worked = self.current_job_working_time
        if job.timeout and job.timeout > 0 and worked > job.timeout + self.timeout_grace_s:
            log.warning("job over its time limit of %s s and not reacting: stopping it",
                        job.timeout)
            self._kill_reason = "timeout"
            self.kill_horse()
        elif self._stop_signal_at is not None and \
                time.monotonic() - self._stop_signal_at > self.shutdown_grace_s:
            log.warning("shutdown grace of %.0f s over: handing the job back to the queue",
                        self.shutdown_grace_s)
            self._kill_reason = "shutdown"
            self.kill_horse()

    def teardown(self):
        """RQ's teardown writes the worker's death; with Redis away that fails, and the pubsub
        thread of this (abandoned) worker object must stop all the same."""
        try:
            super().teardown()
        except (redis.exceptions.ConnectionError, redis.exceptions.TimeoutError):
            thread = getattr(self, "pubsub_thread", None)
            if thread is not None:
                thread.stop()
                thread.join(timeout=1)
                try:
                    self.pubsub.close()
                except Exception:
                    pass
            raise

    def handle_warm_shutdown_request(self):
        super().handle_warm_shutdown_request()
        self._stop_signal_at = time.monotonic()

    def request_force_stop(self, signum, frame):
        """Second SIGTERM/SIGINT: stop the horse now and hand its job back, then exit."""
        job = self.get_current_job() if self.horse_pid else None
        if job is not None:
            self._kill_reason = "shutdown"
            self.kill_horse()
            self.wait_for_horse()
            requeue(self.connection, record_id_of(job), reason="worker stopped", count_loss=False)
            self._horse_pid = 0
        super().request_force_stop(signum, frame)

    def handle_work_horse_killed(self, job, retpid, ret_val, rusage):
        if self._kill_reason == "shutdown":
            log.info("work horse stopped for shutdown; the job goes back to the queue")
            return  # not a crash: handle_job_failure below hands the job back
        if self._kill_reason == "timeout":
            # (RQ zeroes the working time before this hook, so the reason is ours to tell)
            records.transition(self.connection, record_id_of(job), records.FAILED,
                               only_from=records.ACTIVE, finished_at=records.now_iso(),
                               error=records.problem(
                                   "timeout", "Timed out",
                                   f"the job ran longer than its limit of {job.timeout} s and "
                                   "was stopped", 504))
            return
        super().handle_work_horse_killed(job, retpid, ret_val, rusage)

    def handle_job_failure(self, job, queue, started_job_registry=None, exc_string=""):
        if not self.is_horse and self._kill_reason == "shutdown":
            # RQ's own bookkeeping only (not the service's "failed"), then back on the queue
            Worker.handle_job_failure(self, job, queue, started_job_registry=started_job_registry,
                                      exc_string=exc_string)
            requeue(self.connection, record_id_of(job),
                    reason="worker shut down before the job finished", count_loss=False)
            return
        super().handle_job_failure(job, queue, started_job_registry=started_job_registry,
                                   exc_string=exc_string)

    # -- the work horse ----------------------------------------------------------------------

    def main_work_horse(self, job, queue):
        _die_with_parent()
        if os.getppid() == 1:  # the worker died between fork and prctl
            os._exit(1)
        super().main_work_horse(job, queue)


# ---- running one worker ----------------------------------------------------------------------

@dataclass
class OpsSettings:
    """Fault-tolerance settings of a worker, environment ``BCCMESH_...`` (the rest, Redis URL,
    queue, heartbeat interval, limits, comes from jobs.settings)."""

    lost_after_s: float = DEFAULT_LOST_AFTER_S
    reaper_interval_s: float = DEFAULT_INTERVAL_S
    shutdown_grace_s: float = DEFAULT_SHUTDOWN_GRACE_S
    timeout_grace_s: float = DEFAULT_TIMEOUT_GRACE_S
    worker_ttl_s: int = DEFAULT_WORKER_TTL_S

    @classmethod
    def from_env(cls) -> "OpsSettings":
        env = os.environ
        return cls(
            lost_after_s=float(env.get("BCCMESH_LOST_AFTER_S", DEFAULT_LOST_AFTER_S)),
            reaper_interval_s=float(env.get("BCCMESH_REAPER_INTERVAL_S", DEFAULT_INTERVAL_S)),
            shutdown_grace_s=float(env.get("BCCMESH_SHUTDOWN_GRACE_S", DEFAULT_SHUTDOWN_GRACE_S)),
            timeout_grace_s=float(env.get("BCCMESH_TIMEOUT_GRACE_S", DEFAULT_TIMEOUT_GRACE_S)),
            worker_ttl_s=int(env.get("BCCMESH_WORKER_TTL_S", DEFAULT_WORKER_TTL_S)))


def connect(url: str, socket_timeout: float | None = None) -> redis.Redis:
    """A client that gives up connecting after 3 s (RQ sets the read timeout above its BLPOP)."""
    tcp = {} if url.startswith("unix:") else {"socket_keepalive": True}
    return redis.Redis.from_url(url, socket_connect_timeout=3, socket_timeout=socket_timeout,
                                health_check_interval=15, **tcp)


def _preload() -> None:
    """Import the mesher once in the worker, so that each forked work horse starts with it
    loaded (instead of importing numpy, meshio and the core anew for every job)."""
    import importlib

    try:
        import mesher

        for name in ("mesher._core", "mesher.io", "mesher.io.readers", "mesher.io.writers",
                     "mesher.api", "mesher.domain", "mesher.csg", "mesher.stats", "mesher.channel",
                     "meshio", "worker.tasks"):
            try:
                importlib.import_module(name)
            except ImportError:
                pass
        for attr in ("generate", "write_mesh", "compute_stats"):  # lazy attributes
            getattr(mesher, attr, None)
    except ImportError as exc:  # a worker without the core fails its jobs, visibly
        log.error("the mesher cannot be imported: %s", exc)


def run_worker(settings: Settings | None = None, ops: OpsSettings | None = None, *,
               name: str | None = None, burst: bool = False, max_jobs: int | None = None,
               log_level: str = "INFO") -> int:
    """Run one worker until SIGTERM/SIGINT (with ``burst``: until the queue is empty; with
    ``max_jobs``: after that many jobs), reconnecting to Redis as often as it takes, and reaping
    the jobs of vanished workers in the background. Returns the exit status."""
    settings = settings or get_settings()
    ops = ops or OpsSettings.from_env()
    if not settings.redis_url:
        raise SystemExit("bccmesh worker: BCCMESH_REDIS_URL is not set")
    logs.configure(log_level)
    _preload()
    stop = {"requested": False}

    def on_signal(signum, frame):  # between RQ work loops (while reconnecting): just stop
        stop["requested"] = True

    reaper = ReaperThread(lambda: connect(settings.redis_url, socket_timeout=10),
                          interval_s=ops.reaper_interval_s, lost_after_s=ops.lost_after_s)
    reaper.start()
    wait = 0.5
    hand_back: str | None = None
    try:
        while not stop["requested"]:
            signal.signal(signal.SIGTERM, on_signal)
            signal.signal(signal.SIGINT, on_signal)
            worker = None
            try:
                conn = connect(settings.redis_url)
                conn.ping()
                if hand_back is not None:
                    requeue(conn, hand_back, reason="its worker lost Redis while it ran",
                            count_loss=False, expect_worker=name)
                    hand_back = None
                worker = ResilientWorker(
                    [_JobBindingQueue(settings.queue_name, connection=conn,
                                      serializer=JSONSerializer)],
                    connection=conn, name=name, settings=settings,
                    default_result_ttl=settings.result_ttl_s,
                    job_monitoring_interval=max(1, int(settings.heartbeat_s)),
                    worker_ttl=ops.worker_ttl_s, shutdown_grace_s=ops.shutdown_grace_s,
                    timeout_grace_s=ops.timeout_grace_s,
                    redis_outage_grace_s=ops.lost_after_s / 2)
                name = worker.name  # the same name again after a reconnection
                logs.bind_worker(worker.name)
                wait = 0.5
                worker.work(burst=burst, logging_level=log_level, max_jobs=max_jobs)
                if _stop_requested(worker) or burst or max_jobs is not None:
                    return 0
                log.warning("worker loop ended (Redis trouble); reconnecting")
            except StopRequested:
                return 0
            except NameTaken as exc:
                log.error("bccmesh worker: %s", exc)
                return 2
            except (redis.exceptions.ConnectionError, redis.exceptions.TimeoutError,
                    redis.exceptions.BusyLoadingError, OSError) as exc:
                log.warning("Redis unreachable (%s); retrying in %.1f s", exc, wait)
            if worker is not None and worker.job_to_hand_back is not None:
                hand_back, worker.job_to_hand_back = worker.job_to_hand_back, None
            if worker is not None and _stop_requested(worker):
                return 0
            deadline = time.monotonic() + wait
            while not stop["requested"] and time.monotonic() < deadline:
                time.sleep(0.1)
            wait = min(wait * 2, MAX_RECONNECT_WAIT_S)
        return 0
    finally:
        reaper.stop()
        logs.bind_worker(None)


def main(argv: list[str] | None = None) -> int:
    """``python -m worker.supervisor [--burst] [--name NAME]``: one worker, settings from env."""
    import argparse

    parser = argparse.ArgumentParser(prog="python -m worker.supervisor", description=main.__doc__)
    parser.add_argument("--burst", action="store_true", help="quit when the queue is empty")
    parser.add_argument("--name", help="worker name (default: host.pid.random)")
    parser.add_argument("--log-level", default=os.environ.get("BCCMESH_LOG_LEVEL", "INFO"))
    args = parser.parse_args(argv)
    return run_worker(name=args.name, burst=args.burst, log_level=args.log_level)


if __name__ == "__main__":
    raise SystemExit(main())
