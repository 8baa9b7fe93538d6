"""Our own job records in Redis (the Redis contract of the team brief), shared by API and workers.

RQ's job hashes and results expire on RQ's TTLs; what clients see lives here, kept for the
retention period:

* ``bccmesh:job:{id}``: hash with the fields of :data:`FIELDS` (strings; JSON for options/error/formats);
* ``bccmesh:owner:{owner}:jobs``: sorted set of the owner's job ids, score = created time;
* ``bccmesh:owner:{owner}:active``: set of the owner's queued or running jobs (the limit);
* ``bccmesh:jobs``: sorted set of all job ids by created time (the retention sweep).

Status changes go through :func:`transition`, one Lua script, so that a canceled or finished job
is never set back to running by a late worker. Pure Python + redis: no mesher import.
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from datetime import datetime, timezone
from typing import Any, Iterable, Optional

import redis

from . import defaults as d

PREFIX = d.KEY_PREFIX

QUEUED, RUNNING, SUCCEEDED, FAILED, CANCELED = "queued", "running", "succeeded", "failed", "canceled"
STATUSES = (QUEUED, RUNNING, SUCCEEDED, FAILED, CANCELED)
ACTIVE = (QUEUED, RUNNING)
FINAL = (SUCCEEDED, FAILED, CANCELED)
ERROR_CLASSES = ("input", "crash", "timeout", "lost", "canceled", "storage")

FIELDS = ("id", "owner", "status", "created_at", "started_at", "finished_at", "progress_stage",
          "progress_fraction", "options", "input_kind", "input_name", "input_file", "error",
          "attempts", "worker", "heartbeat_at", "estimated_tets", "timeout_s", "body_sha256",
          "losses", "formats")


def job_key(job_id: str) -> str:
    return f"{PREFIX}:job:{job_id}"


def owner_jobs_key(owner: str) -> str:
    return f"{PREFIX}:owner:{owner}:jobs"


def owner_active_key(owner: str) -> str:
    return f"{PREFIX}:owner:{owner}:active"


ALL_JOBS_KEY = f"{PREFIX}:jobs"


def now_iso() -> str:
    """ISO 8601 UTC with microseconds and a Z, e.g. 2026-12-12T10:41:35.123456Z."""
    return datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


def parse_iso(s: str) -> float:
    t = datetime.fromisoformat(s.replace("Z", "+00:00"))
    return (t if t.tzinfo else t.replace(tzinfo=timezone.utc)).timestamp()


@dataclass
class JobRecord:
    id: str
    owner: str
    status: str = QUEUED
    created_at: str = field(default_factory=now_iso)
    started_at: Optional[str] = None
    finished_at: Optional[str] = None
    progress_stage: Optional[str] = None
    progress_fraction: float = 0.0
    options: dict = field(default_factory=dict)
    input_kind: str = "csg"            # csg | volume
    input_name: Optional[str] = None   # the client's file name (or "csg.json")
    input_file: Optional[str] = None   # file name inside the job folder, e.g. input.tif
    error: Optional[dict] = None       # problem JSON with error_class
    attempts: int = 0
    worker: Optional[str] = None
    heartbeat_at: Optional[str] = None
    estimated_tets: int = 0
    timeout_s: int = 0
    body_sha256: Optional[str] = None
    losses: int = 0                    # times its worker vanished (jobs.reaper)
    formats: Optional[list] = None     # download formats to write (None: a record of before)

    @property
    def active(self) -> bool:
        return self.status in ACTIVE

    def to_hash(self) -> dict[str, str]:
        out = {}
        for k in FIELDS:
            v = getattr(self, k)
            if v is None:
                continue
            out[k] = json.dumps(v) if k in ("options", "error", "formats") else str(v)
        return out

    @classmethod
    def from_hash(cls, h: dict) -> "JobRecord":
        h = {(k.decode() if isinstance(k, bytes) else k): (v.decode() if isinstance(v, bytes) else v)
             for k, v in h.items()}
        kw: dict[str, Any] = {k: h[k] for k in FIELDS if k in h}
        for k in ("options", "error", "formats"):
            if k in kw:
                kw[k] = json.loads(kw[k])
        kw["progress_fraction"] = float(kw.get("progress_fraction", 0.0))
        for k in ("attempts", "estimated_tets", "timeout_s", "losses"):
            kw[k] = int(kw.get(k, 0))
        return cls(**kw)


def create(r: redis.Redis, rec: JobRecord) -> None:
    """Stores a new record and indexes it (owner list, owner's active set, retention index)."""
    score = parse_iso(rec.created_at)
    p = r.pipeline(transaction=True)
    p.hset(job_key(rec.id), mapping=rec.to_hash())
    p.zadd(owner_jobs_key(rec.owner), {rec.id: score})
    p.zadd(ALL_JOBS_KEY, {rec.id: score})
    if rec.active:
        p.sadd(owner_active_key(rec.owner), rec.id)
    p.execute()


def get(r: redis.Redis, job_id: str) -> Optional[JobRecord]:
    h = r.hgetall(job_key(job_id))
    return JobRecord.from_hash(h) if h else None


async def get_async(r, job_id: str) -> Optional[JobRecord]:
    """:func:`get` on a ``redis.asyncio`` client (the API's reads): one HGETALL."""
    h = await r.hgetall(job_key(job_id))
    return JobRecord.from_hash(h) if h else None


# A page of an owner's jobs in one round trip: KEYS[1] the owner's sorted set; ARGV[1], ARGV[2]
# the rank range, ARGV[3] the job key prefix. Returns {total, id1, hash1, id2, hash2, ...}, a
# hash as its flat field/value list. The job keys are built in the script (not in KEYS): one
# Redis holds them all, and the page is only known once the range is read.
_LIST_PAGE = """
local ids = redis.call('ZREVRANGE', KEYS[1], ARGV[1], ARGV[2])
local out = {redis.call('ZCARD', KEYS[1])}
for _, id in ipairs(ids) do
  out[#out + 1] = id
  out[#out + 1] = redis.call('HGETALL', ARGV[3] .. id)
end
return out
"""


def _list_page_args(owner: str, offset: int, limit: int) -> tuple:
    return (_LIST_PAGE, 1, owner_jobs_key(owner), offset, offset + limit - 1, job_key(""))


def _list_page(raw: list) -> tuple[list[JobRecord], int]:
    recs = []
    for i in range(1, len(raw) - 1, 2):
        flat = raw[i + 1]
        if flat:  # a job removed between its index and its record: skipped
            recs.append(JobRecord.from_hash(dict(zip(flat[::2], flat[1::2]))))
    return recs, int(raw[0])


def list_owner(r: redis.Redis, owner: str, offset: int, limit: int) -> tuple[list[JobRecord], int]:
    """The owner's jobs, newest first, and the owner's total (one round trip)."""
    return _list_page(r.eval(*_list_page_args(owner, offset, limit)))


async def list_owner_async(r, owner: str, offset: int, limit: int) -> tuple[list[JobRecord], int]:
    """:func:`list_owner` on a ``redis.asyncio`` client."""
    return _list_page(await r.eval(*_list_page_args(owner, offset, limit)))


def count_active(r: redis.Redis, owner: str) -> int:
    """The owner's queued or running jobs. The set is a candidate list: members whose record
    says otherwise (finished by a writer that does not keep the set, or removed) are dropped."""
    key = owner_active_key(owner)
    ids = [i.decode() if isinstance(i, bytes) else i for i in r.smembers(key)]
    if not ids:
        return 0
    p = r.pipeline(transaction=False)
    for i in ids:
        p.hget(job_key(i), "status")
    stale, n = [], 0
    for i, s in zip(ids, p.execute()):
        s = s.decode() if isinstance(s, bytes) else s
        if s in ACTIVE:
            n += 1
        else:
            stale.append(i)
    if stale:
        r.srem(key, *stale)
    return n


# KEYS[1] job hash, KEYS[2] owner's active set (may be ""). ARGV[1] comma-separated statuses the
# job must be in ("" = any existing), ARGV[2] new status, ARGV[3] "1" when the new status is
# active, ARGV[4] job id, ARGV[5...] field/value pairs; ARGV[5]="+attempts" increments.
# Returns the old status, or false when the job is missing or not in an allowed status.
_TRANSITION = """
local cur = redis.call('HGET', KEYS[1], 'status')
if not cur then return false end
if ARGV[1] ~= '' then
  local ok = false
  for s in string.gmatch(ARGV[1], '([^,]+)') do if s == cur then ok = true end end
  if not ok then return false end
end
redis.call('HSET', KEYS[1], 'status', ARGV[2])
local i = 5
while i <= #ARGV do
  if ARGV[i] == '+attempts' then
    redis.call('HINCRBY', KEYS[1], 'attempts', 1)
    i = i + 1
  elseif ARGV[i+1] == '\\0' then
    redis.call('HDEL', KEYS[1], ARGV[i])
    i = i + 2
  else
    redis.call('HSET', KEYS[1], ARGV[i], ARGV[i+1])
    i = i + 2
  end
end
if KEYS[2] ~= '' then
  if ARGV[3] == '1' then redis.call('SADD', KEYS[2], ARGV[4]) else redis.call('SREM', KEYS[2], ARGV[4]) end
end
return cur
"""


def transition(r: redis.Redis, job_id: str, to: str, *, only_from: Iterable[str] = (),
               increment_attempts: bool = False, owner: Optional[str] = None,
               **fields: Any) -> Optional[str]:
    """Atomically sets the status (and fields; None deletes a field) if the job exists and its
    status is one of ``only_from`` (any when empty). Returns the previous status, or None when
    nothing changed. Keeps the owner's active set in step."""
    if to not in STATUSES:
        raise ValueError(f"unknown status {to!r}")
    if owner is None:
        owner = r.hget(job_key(job_id), "owner")
        if owner is None:
            return None
        owner = owner.decode() if isinstance(owner, bytes) else owner
    args: list[str] = [",".join(only_from), to, "1" if to in ACTIVE else "0", job_id]
    if increment_attempts:
        args.append("+attempts")
    for k, v in fields.items():
        if k not in FIELDS:
            raise ValueError(f"unknown job record field {k!r}")
        if v is None:
            args += [k, "\\0"]
        else:
            args += [k, json.dumps(v) if k in ("options", "error") else str(v)]
    old = r.eval(_TRANSITION, 2, job_key(job_id), owner_active_key(owner), *args)
    if old is None:
        return None
    return old.decode() if isinstance(old, bytes) else old


# Progress: only while running; returns the current status so the worker sees a cancel.
_PROGRESS = """
local cur = redis.call('HGET', KEYS[1], 'status')
if cur == 'running' then
  redis.call('HSET', KEYS[1], 'progress_stage', ARGV[1], 'progress_fraction', ARGV[2], 'heartbeat_at', ARGV[3])
end
return cur
"""


def set_progress(r: redis.Redis, job_id: str, stage: str, fraction: float) -> Optional[str]:
    cur = r.eval(_PROGRESS, 1, job_key(job_id), stage, repr(float(fraction)), now_iso())
    return cur.decode() if isinstance(cur, bytes) else cur


_HEARTBEAT = """
if redis.call('HGET', KEYS[1], 'status') == 'running' then
  redis.call('HSET', KEYS[1], 'heartbeat_at', ARGV[1])
  return 1
end
return 0
"""


def heartbeat(r: redis.Redis, job_id: str) -> bool:
    return bool(r.eval(_HEARTBEAT, 1, job_key(job_id), now_iso()))


def status(r: redis.Redis, job_id: str) -> Optional[str]:
    s = r.hget(job_key(job_id), "status")
    return s.decode() if isinstance(s, bytes) else s


def delete(r: redis.Redis, job_id: str, owner: str) -> None:
    p = r.pipeline(transaction=True)
    p.delete(job_key(job_id))
    p.zrem(owner_jobs_key(owner), job_id)
    p.srem(owner_active_key(owner), job_id)
    p.zrem(ALL_JOBS_KEY, job_id)
    p.execute()


def created_before(r: redis.Redis, t: float) -> list[str]:
    """Ids of jobs created before the epoch time t (the retention sweep)."""
    return [i.decode() if isinstance(i, bytes) else i for i in r.zrangebyscore(ALL_JOBS_KEY, "-inf", t)]


def problem(error_class: str, title: str, detail: str, status: int = 422, **extra: Any) -> dict:
    """The problem object stored as a failed job's ``error`` (RFC 9457 fields + error_class)."""
    if error_class not in ERROR_CLASSES:
        raise ValueError(f"unknown error_class {error_class!r}")
    return {"type": f"https://bccmesh.example/problems/job-{error_class}", "title": title,
            "status": status, "detail": detail, "error_class": error_class, **extra}


def epoch() -> float:
    return time.time()
