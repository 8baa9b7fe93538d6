"""Retention: jobs (records and files) older than RETENTION_HOURS are removed.

Unfinished jobs are canceled first (their work horse is stopped), so nothing keeps writing into a
removed folder."""
from __future__ import annotations

import time

import redis

from jobs.storage import Storage

from jobs import records


def sweep(r: redis.Redis, storage: Storage, retention_hours: float) -> int:
    """Removes every job created more than ``retention_hours`` ago; returns how many."""
    cutoff = time.time() - retention_hours * 3600
    n = 0
    for job_id in records.created_before(r, cutoff):
        rec = records.get(r, job_id)
        if rec is None:
            r.zrem(records.ALL_JOBS_KEY, job_id)
            continue
        if rec.active:
            records.transition(r, job_id, records.CANCELED, only_from=records.ACTIVE,
                               owner=rec.owner, finished_at=records.now_iso(),
                               error=records.problem("canceled", "Expired",
                                                     "the job outlived the retention period", 410))
            from jobs.queue import stop
            stop(r, job_id)
        storage.delete(job_id)
        records.delete(r, job_id, rec.owner)
        n += 1
    return n
