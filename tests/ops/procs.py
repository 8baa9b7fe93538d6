"""The ops tests' processes (tests.support.procs) with fast fault-tolerance settings and the
fixture jobs allowed, job submission through the record contract, waiting for states."""
from __future__ import annotations

import json
import time
from datetime import datetime, timezone
from pathlib import Path

from rq import Queue
from rq.serializers import JSONSerializer

from tests.support.procs import ROOT, ApiProc, WorkerProc, clean_env  # noqa: F401  (ROOT re-exported)

#: small fault-tolerance settings so that the tests see detection within seconds
FAST = {"BCCMESH_HEARTBEAT_S": "1", "BCCMESH_LOST_AFTER_S": "4", "BCCMESH_REAPER_INTERVAL_S": "1",
        "BCCMESH_TIMEOUT_GRACE_S": "1", "BCCMESH_SHUTDOWN_GRACE_S": "30",
        "BCCMESH_PROGRESS_INTERVAL_S": "0.05"}


def env_for(redis_url: str, storage: Path | None = None, **extra: str) -> dict[str, str]:
    from tests.ops.jobs import FIXTURES

    return clean_env({"redis_url": redis_url, "storage_dir": storage,
                      "worker_extra_tasks": FIXTURES, "admin_owners": "ops"},
                     **{**FAST, **extra})


def start_worker(redis_url: str, logdir: Path, name: str, **env: str) -> WorkerProc:
    """A worker named NAME whose storage is LOGDIR/storage and log LOGDIR/NAME.log."""
    logdir = Path(logdir)
    return WorkerProc(env_for(redis_url, logdir / "storage", **env), logdir / f"{name}.log",
                      name=name).start()


def start_api(redis_url: str, workdir: Path, keys_file: Path, **env: str) -> ApiProc:
    """``bccmesh serve --workers 0`` over WORKDIR/storage with the fixture keys."""
    workdir = Path(workdir)
    return ApiProc(env_for(redis_url, workdir / "storage", BCCMESH_API_KEYS_FILE=str(keys_file),
                           **env), workdir / "api.log", serve=True).start()


def _now() -> str:
    return datetime.now(timezone.utc).isoformat().replace("+00:00", "Z")


def submit_fixture(conn, job_id: str, func: str, *args, timeout: int = 60) -> None:
    """A queued job record (jobs.records, as the API creates it) whose RQ job runs fixture
    ``func`` instead of worker.tasks.run_job."""
    from jobs import records

    records.create(conn, records.JobRecord(id=job_id, owner="ops-test", input_name="fixture",
                                           timeout_s=timeout))
    q = Queue("bccmesh", connection=conn, serializer=JSONSerializer)
    q.enqueue(func, job_id, *args, job_id=job_id, job_timeout=timeout, result_ttl=600,
              failure_ttl=600)


def record(conn, job_id: str) -> dict[str, str]:
    rec = conn.hgetall(f"bccmesh:job:{job_id}")
    return {(k.decode() if isinstance(k, bytes) else k): (v.decode() if isinstance(v, bytes) else v)
            for k, v in rec.items()}


def error_class(rec: dict) -> str | None:
    return json.loads(rec["error"]).get("error_class") if rec.get("error") else None


def wait_for(predicate, timeout: float, what: str, interval: float = 0.1):
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(interval)


def wait_status(conn, job_id: str, statuses, timeout: float) -> dict[str, str]:
    statuses = {statuses} if isinstance(statuses, str) else set(statuses)
    return wait_for(lambda: (r := record(conn, job_id)).get("status") in statuses and r,
                    timeout, f"job {job_id} to reach {sorted(statuses)}")
