"""The job function ``run_job(job_id)``: load the input, mesh it, write the files, finish the record.

Runs inside an RQ work horse (a process forked per job), so a crash of the C++ core kills the
horse, never the worker; the worker then fails the record with ``error_class: crash``
(``worker.bccworker``). Typed mesher errors fail the job with ``error_class: input`` here.
"""
from __future__ import annotations

import logging
import os
import time
from typing import Optional

import redis

from jobs import defaults as d
from jobs.settings import Settings, get_settings
from jobs.storage import Storage, storage_trouble

from mesher.pipeline import READING

from jobs import records

log = logging.getLogger("bccmesh.worker")


def _connection(settings: Settings) -> redis.Redis:
    try:
        from rq import get_current_job
        job = get_current_job()
        if job is not None:
            return job.connection
    except Exception:
        pass
    from jobs.queue import connect
    return connect(settings.redis_url, socket_timeout=None)


class ProgressForwarder:
    """The core's progress callback: writes (stage, fraction) to the record at most every
    ``interval`` seconds (and at each new stage), and returns False once the job was canceled,
    which makes the core stop (``mesher.Canceled``)."""

    def __init__(self, r: redis.Redis, job_id: str, interval: float):
        self.r, self.job_id, self.interval = r, job_id, interval
        self._last = 0.0
        self._stage: Optional[str] = None
        self.canceled = False

    def __call__(self, stage: str, fraction: float) -> bool:
        now = time.monotonic()
        if stage == self._stage and now - self._last < self.interval:
            return not self.canceled
        self._stage, self._last = stage, now
        fraction = min(max(float(fraction), 0.0), 1.0)
        cur = records.set_progress(self.r, self.job_id, str(stage), fraction)
        if cur != records.RUNNING:
            self.canceled = True
        return not self.canceled


def _fail(r: redis.Redis, job_id: str, error: dict) -> None:
    records.transition(r, job_id, records.FAILED, only_from=records.ACTIVE,
                       finished_at=records.now_iso(), error=error)


def start(r: redis.Redis, job_id: str) -> Optional[records.JobRecord]:
    """Marks the job running (attempts + 1, worker, heartbeat); None when it is not queued."""
    now = records.now_iso()
    old = records.transition(r, job_id, records.RUNNING, only_from=(records.QUEUED,),
                             increment_attempts=True, started_at=now, heartbeat_at=now,
                             worker=os.environ.get("RQ_WORKER_ID", f"pid-{os.getpid()}"),
                             progress_stage=READING, progress_fraction=0.0)
    return records.get(r, job_id) if old is not None else None


def mesh_outputs(storage: Storage, job_id: str, formats) -> list:
    """The job's mesh files: one output per writer of the job's download formats (``formats``,
    from ``jobs.defaults.job_formats``: only what the job asked for, as all the writers
    together take many times the meshing's time on a large mesh), to the file listed first for
    that writer; a format's other files (vtu's patches) are the ones its writer puts beside that
    file, which :func:`check_mesh_files` verifies."""
    from mesher.pipeline import MeshOutput

    first: dict[str, str] = {}
    for f in formats:
        name, fmt = d.MESH_FILES[f]
        first.setdefault(fmt, name)
    return [MeshOutput(storage.path(job_id, name), fmt) for fmt, name in first.items()]


def check_mesh_files(storage: Storage, job_id: str, formats, written) -> None:
    """Every file of the job's formats was written: a download never finds a file missing
    because a writer names its side files otherwise than MESH_FILES says."""
    missing = [d.MESH_FILES[f][0] for f in formats
               if storage.path(job_id, d.MESH_FILES[f][0]) not in set(written)]
    if missing:
        raise RuntimeError(f"the writers did not write {', '.join(missing)}")


def run_job(job_id: str) -> dict:
    settings = get_settings()
    r = _connection(settings)
    storage = Storage(settings.storage_dir)
    rec = start(r, job_id)
    if rec is None:
        return {"job": job_id, "status": records.status(r, job_id) or "missing"}

    import mesher
    from mesher.options import validate_options
    from mesher.pipeline import mesh_file
    from mesher.preview import PreviewOutput

    progress = ProgressForwarder(r, job_id, settings.progress_interval_s)
    try:
        opts = validate_options(rec.options)
        formats = d.job_formats(rec.formats)
        outputs = [*mesh_outputs(storage, job_id, formats),  # and the web page's 3-D preview
                   PreviewOutput(storage.path(job_id, d.PREVIEW_FILE))]
        run = mesh_file(storage.path(job_id, rec.input_file), outputs, opts,
                        stats_path=storage.path(job_id, d.STATS_FILE), source=rec.input_name,
                        max_voxels=settings.max_voxels, progress=progress)
        check_mesh_files(storage, job_id, formats, run.files)
    except mesher.Canceled:
        storage.delete(job_id)
        return {"job": job_id, "status": records.CANCELED}
    except mesher.LimitError as e:
        _fail(r, job_id, records.problem("input", "Limit exceeded", _detail(e, rec, storage),
                                         413, limit=e.limit, value=e.value, field=e.field))
        return {"job": job_id, "status": records.FAILED}
    except mesher.InputError as e:
        _fail(r, job_id, records.problem("input", "The input cannot be meshed",
                                         _detail(e, rec, storage), 422, field=e.field))
        return {"job": job_id, "status": records.FAILED}
    except FileNotFoundError:
        if records.status(r, job_id) == records.CANCELED:  # its folder was deleted under us
            return {"job": job_id, "status": records.CANCELED}
        raise
    except OSError as e:
        trouble = storage_trouble(e, storage.job_dir(job_id))
        if trouble is None:
            raise
        for name, _fmt in d.MESH_FILES.values():  # no half set of outputs
            for p in storage.path(job_id, name).parent.glob(f"*{name}*"):
                p.unlink(missing_ok=True)
        _fail(r, job_id, records.problem("storage", "The output does not fit",
                                         f"the job's files could not be written: the storage "
                                         f"{trouble}", 507))
        return {"job": job_id, "status": records.FAILED}
    old = records.transition(r, job_id, records.SUCCEEDED, only_from=(records.RUNNING,),
                             finished_at=records.now_iso(), progress_stage="done",
                             progress_fraction=1.0)
    if old is None and records.status(r, job_id) == records.CANCELED:
        storage.delete(job_id)
        return {"job": job_id, "status": records.CANCELED}
    return {"job": job_id, "status": records.SUCCEEDED}


def _detail(e, rec: records.JobRecord, storage: Storage) -> str:
    """The error's field and message, with the stored file's name replaced by the client's."""
    msg = f"{e.field}: {e.detail}" if getattr(e, "field", None) else str(e.detail)
    if rec.input_file and rec.input_name:
        msg = msg.replace(rec.input_file, rec.input_name)
    return _clean(msg, storage)


def _clean(msg: str, storage: Storage) -> str:
    """Never a server path in a user-facing message."""
    return str(msg).replace(str(storage.jobs.resolve()) + "/", "").replace(str(storage.jobs) + "/", "")
