"""The reaper: finds jobs whose worker vanished (process killed, machine gone, network cut) and
either queues them once more or fails them with ``error_class: lost`` (docs/design.md §4).

A running job's record carries ``heartbeat_at``, renewed every few seconds by the worker process
that watches the job's work horse (worker.supervisor). A record that says ``running`` but whose
heartbeat (or start) is older than ``lost_after_s`` has lost its worker. The first time, the job
goes back on the queue; the second time (``losses`` reaches ``MAX_LOSSES``) it fails with
``lost``, so no job stays ``running`` forever and a job that kills every machine it lands on
stops doing so.

Every worker (and the API) runs :func:`reap` every ``interval_s``; a Redis lock makes one of them
do the work at a time. Each record is changed in a WATCH/MULTI transaction together with the RQ
queue, so a job that finishes at the same moment is left alone, and a requeued job is never
``queued`` in our record without being on the RQ queue.
"""
from __future__ import annotations

import json
import logging
import threading
from dataclasses import dataclass, field
from datetime import datetime, timezone

import redis
from rq import Queue
from rq.exceptions import NoSuchJobError
from rq.job import Job
from rq.registry import FailedJobRegistry
from rq.serializers import JSONSerializer

from . import defaults as d
from . import metrics as jobmetrics
from . import records
from .queue import connect

log = logging.getLogger("bccmesh.reaper")

TITLES = {"lost": "The job's worker vanished", "crash": "The mesher process died",
          "timeout": "The job ran over its time limit"}

#: the one RQ queue of bccmesh, the function every job runs and the keys of the job records,
#: named here for the reaper's readers; owned by jobs.defaults and jobs.records
QUEUE_NAME = d.QUEUE_NAME
JOB_FUNC = d.JOB_FUNCTION
job_key = records.job_key
JOB_KEY_PREFIX = records.job_key("")
LOCK_KEY = f"{d.KEY_PREFIX}:reaper:lock"

#: a job whose worker vanished this many times fails with error_class lost
MAX_LOSSES = 2
#: (the silence after which a running job has lost its worker, and how often the reapers look,
#: are settings: jobs.defaults.LOST_AFTER_S and REAPER_INTERVAL_S)
DEFAULT_LOST_AFTER_S = d.LOST_AFTER_S
DEFAULT_INTERVAL_S = d.REAPER_INTERVAL_S


def utcnow() -> datetime:
    return datetime.now(timezone.utc)


def isoformat(t: datetime) -> str:
    return t.astimezone(timezone.utc).isoformat().replace("+00:00", "Z")


def _parse_time(value) -> datetime | None:
    if not value:
        return None
    if isinstance(value, bytes):
        value = value.decode()
    try:
        t = datetime.fromisoformat(value.replace("Z", "+00:00"))
    except ValueError:
        return None
    return t if t.tzinfo else t.replace(tzinfo=timezone.utc)


def _decode(rec: dict) -> dict[str, str]:
    return {(k.decode() if isinstance(k, bytes) else k): (v.decode() if isinstance(v, bytes) else v)
            for k, v in rec.items()}


def _queue(conn: redis.Redis) -> Queue:
    return Queue(QUEUE_NAME, connection=conn, serializer=JSONSerializer)


def _rq_job(conn: redis.Redis, job_id: str) -> Job | None:
    try:
        return Job.fetch(job_id, connection=conn, serializer=JSONSerializer)
    except NoSuchJobError:
        return None


def _started_entries(conn: redis.Redis, queue: Queue, job_id: str) -> list[str]:
    """The job's entries (``job_id:execution_id``) in RQ's started registry, read from the
    registry itself: RQ's execution records expire ~60 s after their worker's last beat, so
    ``job.get_executions()`` raises for a job whose worker died a while ago."""
    prefix = f"{job_id}:"
    return [m for m, _ in conn.zscan_iter(queue.started_job_registry.key, match=f"{prefix}*")
            if (m.decode() if isinstance(m, bytes) else m).startswith(prefix)]


def _dead_executions(conn: redis.Redis, job_id: str) -> list[str]:
    """The keys of the job's RQ execution records (its registry and each run's hash): every
    run of a job being requeued or failed here is dead, and RQ's own clean-ups
    (``get_executions``) raise on a registry that names an expired run."""
    registry = f"rq:executions:{job_id}"
    runs = [m.decode() if isinstance(m, bytes) else m for m in conn.zrange(registry, 0, -1)]
    return [registry, *(f"rq:execution:{job_id}:{run}" for run in runs)]


def last_sign_of_life(rec: dict[str, str]) -> datetime | None:
    times = [_parse_time(rec.get(k)) for k in ("heartbeat_at", "started_at")]
    times = [t for t in times if t is not None]
    return max(times) if times else None


# ---- the two outcomes for a job whose worker is gone -----------------------------------------

def _watched_record(pipe, key: str, expect_status: str) -> dict[str, str] | None:
    """The job's record, watched for the transaction that follows; None when its status is no
    longer ``expect_status`` (the job finished, was canceled or another reaper took it)."""
    pipe.watch(key)
    rec = _decode(pipe.hgetall(key))
    return rec if rec.get("status") == expect_status else None


def requeue(conn: redis.Redis, job_id: str, *, reason: str, count_loss: bool,
            expect_status: str = "running", expect_worker: str | None = None) -> bool:
    """Put the job back on the queue: our record says ``queued`` again and the RQ job is on the
    RQ queue, in one transaction. ``count_loss``: the worker vanished (counts towards
    MAX_LOSSES); False for a worker that hands the job back on shutdown. Returns False when the
    record changed meanwhile (the job finished, was canceled or another reaper took it)."""
    key = job_key(job_id)
    queue = _queue(conn)
    queue.get_redis_server_version()  # cached before MULTI: enqueue_job asks for it
    with conn.pipeline() as pipe:
        try:
            rec = _watched_record(pipe, key, expect_status)
            if rec is None or (expect_worker is not None
                               and rec.get("worker") not in (None, "", expect_worker)):
                return False
            job = _rq_job(conn, job_id)
            stale = _started_entries(conn, queue, job_id)
            dead = _dead_executions(conn, job_id)
            losses = int(rec.get("losses") or 0) + (1 if count_loss else 0)
            pipe.multi()
            pipe.hset(key, mapping={"status": "queued", "losses": losses,
                                    "progress_stage": "queued", "progress_fraction": 0})
            pipe.hdel(key, "started_at", "worker", "heartbeat_at")
            pipe.delete(*dead)
            if job is None:
                queue.enqueue(JOB_FUNC, job_id, job_id=job_id, pipeline=pipe)
            else:
                if stale:
                    pipe.zrem(queue.started_job_registry.key, *stale)
                pipe.zrem(FailedJobRegistry(queue=queue).key, job_id)
                queue.enqueue_job(job, pipeline=pipe)
            pipe.execute()
        except redis.WatchError:
            return False
    log.warning("job %s requeued: %s", job_id, reason, extra={"job_id": job_id})
    return True


def fail(conn: redis.Redis, job_id: str, error_class: str, detail: str, *,
         expect_status: str = "running") -> bool:
    """Fail the job in our record (status failed, error with error_class) unless it changed
    meanwhile; the RQ job leaves the started registry for the failed one."""
    key = job_key(job_id)
    queue = _queue(conn)
    with conn.pipeline() as pipe:
        try:
            rec = _watched_record(pipe, key, expect_status)
            if rec is None:
                return False
            stale = _started_entries(conn, queue, job_id)
            dead = _dead_executions(conn, job_id)
            pipe.multi()
            pipe.hset(key, mapping={"status": "failed", "finished_at": isoformat(utcnow()),
                                    "error": json.dumps(records.problem(
                                        error_class, TITLES.get(error_class, "The job failed"),
                                        detail, 500))})
            if rec.get("owner"):
                pipe.srem(records.owner_active_key(rec["owner"]), job_id)
            if stale:
                pipe.zrem(queue.started_job_registry.key, *stale)
            pipe.delete(*dead)
            pipe.execute()
        except redis.WatchError:
            return False
    try:
        jobmetrics.record_finished(conn, {**rec, "status": "failed", "error": json.dumps(
            {"error_class": error_class}), "finished_at": isoformat(utcnow())})
    except redis.exceptions.RedisError:
        pass
    log.warning("job %s failed (%s): %s", job_id, error_class, detail, extra={"job_id": job_id})
    return True


# ---- the sweep -------------------------------------------------------------------------------

@dataclass
class ReapReport:
    requeued: list[str] = field(default_factory=list)
    failed: list[str] = field(default_factory=list)
    #: jobs whose handling raised (logged); the sweep went on with the others
    errors: list[str] = field(default_factory=list)
    skipped_locked: bool = False


def reap(conn: redis.Redis, *, lost_after_s: float = DEFAULT_LOST_AFTER_S,
         now: datetime | None = None) -> ReapReport:
    """One sweep over all job records; only one process sweeps at a time."""
    report = ReapReport()
    lock = conn.lock(LOCK_KEY, timeout=max(60.0, 2 * lost_after_s), blocking=False)
    if not lock.acquire(blocking=False):
        report.skipped_locked = True
        return report
    try:
        now = now or utcnow()
        for key in conn.scan_iter(match=f"{JOB_KEY_PREFIX}*", count=1000, _type="HASH"):
            key = key.decode() if isinstance(key, bytes) else key
            job_id = key[len(JOB_KEY_PREFIX):]
            if ":" in job_id:
                continue
            try:
                _reap_one(conn, key, job_id, now, lost_after_s, report)
            except redis.exceptions.ConnectionError:
                raise  # Redis itself is away: the next tick tries again
            except Exception:  # one bad record never stops the sweep for the others
                log.exception("reaper: job %s could not be checked; going on with the others",
                              job_id, extra={"job_id": job_id})
                report.errors.append(job_id)
    finally:
        try:
            lock.release()
        except redis.exceptions.LockError:
            pass
    return report


def _reap_one(conn: redis.Redis, key: str, job_id: str, now: datetime, lost_after_s: float,
              report: ReapReport) -> None:
    status, hb, started, losses = conn.hmget(key, "status", "heartbeat_at", "started_at",
                                             "losses")
    if (status.decode() if isinstance(status, bytes) else status) != "running":
        return
    alive = last_sign_of_life(_decode({"heartbeat_at": hb or "", "started_at": started or ""}))
    if alive is not None and (now - alive).total_seconds() < lost_after_s:
        return
    silent = "never" if alive is None else f"{(now - alive).total_seconds():.0f} s ago"
    if int(losses or 0) + 1 >= MAX_LOSSES:
        if fail(conn, job_id, "lost", f"the job's worker vanished {MAX_LOSSES} times "
                f"(last heartbeat {silent}); it was not run again"):
            report.failed.append(job_id)
    elif requeue(conn, job_id, reason=f"worker silent since {silent}", count_loss=True):
        report.requeued.append(job_id)


class ReaperThread(threading.Thread):
    """Runs :func:`reap` every ``interval_s`` in the background of a worker or the API process,
    with its own Redis client; Redis errors are logged and retried at the next tick."""

    def __init__(self, connect, *, interval_s: float = DEFAULT_INTERVAL_S,
                 lost_after_s: float = DEFAULT_LOST_AFTER_S):
        super().__init__(name="bccmesh-reaper", daemon=True)
        self._connect = connect
        self.interval_s = interval_s
        self.lost_after_s = lost_after_s
        self._stop_event = threading.Event()

    def stop(self) -> None:
        self._stop_event.set()

    def run(self) -> None:
        conn = None
        while not self._stop_event.wait(self.interval_s):
            try:
                conn = conn or self._connect()
                reap(conn, lost_after_s=self.lost_after_s)
            except redis.exceptions.RedisError as exc:
                log.warning("reaper: Redis unavailable (%s); retrying in %.0f s", exc,
                            self.interval_s)
                conn = None
            except Exception:  # never let the reaper die silently
                log.exception("reaper sweep failed")


def start_reaper(settings) -> ReaperThread:
    """Starts the reaper thread of the calling process (each worker, each API process) with its
    own Redis client and the settings' interval and silence; the caller stops it (``stop()``)
    when it shuts down."""
    url = settings.redis_url
    thread = ReaperThread(lambda: connect(url, socket_timeout=d.REAPER_SOCKET_TIMEOUT_S),
                          interval_s=settings.reaper_interval_s,
                          lost_after_s=settings.lost_after_s)
    thread.start()
    return thread
