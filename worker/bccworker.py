"""The one bccmesh worker (:class:`BccWorker`): an RQ worker on the ``bccmesh`` queue whose
fork-per-job work horse runs each job, made to survive faults (worker.supervisor runs it):

* a work horse that dies (segfault, abort, OOM kill, kill -9) fails its job with
  ``error_class: crash``; one killed for running over its time limit with ``timeout``; the worker
  goes on with the next job;
* while a job runs, the worker renews the record's ``heartbeat_at`` every ``heartbeat_s``: the
  reaper (jobs.reaper) recognises a vanished worker by the silence. The horse dies with its
  worker (``PR_SET_PDEATHSIG``), so a requeued job never runs twice at once;
* SIGTERM: the worker stops taking jobs and lets the running one finish within
  ``shutdown_grace_s``; after that (or at a second SIGTERM) it stops the horse and puts the job
  back on the queue, not counted as a loss;
* a Redis error while a horse runs is ridden out for half of ``lost_after_s`` (when the reapers
  could take the job for lost); then the horse is stopped and the job handed back on
  reconnection;
* it runs only job functions on an allow-list (``worker.tasks.run_job`` plus
  ``BCCMESH_WORKER_EXTRA_TASKS``), since a JSON job names its function by a dotted path, and
  sweeps expired jobs (retention).
"""
from __future__ import annotations

import ctypes
import logging
import os
import signal
import socket
import sys
import time
from datetime import datetime, timezone

import redis
from rq import Queue, Worker, worker_registration
from rq.serializers import JSONSerializer
from rq.timeouts import JobTimeoutException

from jobs import defaults as d
from jobs import metrics as jobmetrics
from jobs import records
from jobs.reaper import requeue
from jobs.settings import Settings
from jobs.storage import Storage

from . import logs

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


_PR_SET_PDEATHSIG = 1


def record_id_of(job) -> str:
    """Our job id: the argument of worker.tasks.run_job (the RQ job id normally equals it)."""
    if job.func_name == d.JOB_FUNCTION and job.args:
        return str(job.args[0])
    return job.id


def _die_with_parent() -> None:
    """Linux: the kernel kills this process when the worker that forked it dies."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):
        return


class JobBindingQueue(Queue):
    """The worker logs a job's id the moment it takes it off the queue."""

    @classmethod
    def dequeue_any(cls, *args, **kwargs):
        result = super().dequeue_any(*args, **kwargs)
        if result is not None:
            logs.bind_job(record_id_of(result[0]))
        return result


def stop_requested(worker: Worker) -> bool:
    """SIGTERM/SIGINT reached RQ's handler (idle: it raised StopRequested; busy: it set a flag)."""
    return bool(worker._stop_requested or getattr(worker, "_shutdown_requested_date", None))


class BccWorker(Worker):
    """The one worker of bccmesh: rq.Worker with our job records kept in step with what happens
    to the work horse, an allow-list of job functions, retention sweeps, and made to survive
    faults: the horse dies with its worker, a horse deaf to SIGALRM is killed soon after its time
    limit, SIGTERM finishes or hands back the job, a short Redis outage is ridden out, job ids in
    every log line, job metrics. Its knobs are the settings' (``jobs.settings``)."""

    def __init__(self, *args, settings: Settings, **kw):
        self.settings = settings
        self.storage = Storage(settings.storage_dir)
        self._last_sweep = 0.0
        kw.setdefault("serializer", JSONSerializer)
        kw.setdefault("queue_class", JobBindingQueue)
        kw.setdefault("job_monitoring_interval", max(1, int(settings.heartbeat_s)))
        kw.setdefault("worker_ttl", settings.worker_ttl_s)
        kw.setdefault("default_result_ttl", settings.result_ttl_s)
        kw.setdefault("work_horse_killed_handler", self._horse_killed)
        super().__init__(*args, **kw)
        self.shutdown_grace_s = settings.shutdown_grace_s
        self.timeout_grace_s = settings.timeout_grace_s
        self.max_connection_wait_time = d.MAX_RECONNECT_WAIT_S
        #: past half the silence after which the reapers take the job for lost, its horse is
        #: stopped rather than left running beside a requeued copy
        self.redis_outage_grace_s = settings.lost_after_s / 2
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
        self._job_t0 = time.monotonic()  # RQ zeroes its working time before the killed hook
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
            try:
                records.heartbeat(self.connection, job.id)
            except Exception:
                log.warning("heartbeat of job %s failed", job.id)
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

    # -- the worker's name ----------------------------------------------------------------------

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

    # -- which functions may run ----------------------------------------------------------------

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

    # -- failures, stops and shutdown -----------------------------------------------------------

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
        """RQ's failure path (in the horse after an exception, in the worker after a kill or a
        stop): fail our record unless it is final already; a canceled job's files go. A horse
        stopped for a shutdown is no failure: its job goes back to the queue."""
        if not self.is_horse and self._kill_reason == "shutdown":
            # RQ's own bookkeeping only (not the service's "failed"), then back on the queue
            super().handle_job_failure(job, queue, started_job_registry=started_job_registry,
                                       exc_string=exc_string)
            requeue(self.connection, record_id_of(job),
                    reason="worker shut down before the job finished", count_loss=False)
            return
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

    # -- retention ------------------------------------------------------------------------------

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

    # -- the work horse -------------------------------------------------------------------------

    def main_work_horse(self, job, queue):
        _die_with_parent()
        if os.getppid() == 1:  # the worker died between fork and prctl
            os._exit(1)
        super().main_work_horse(job, queue)
