"""The one settings model of the service and the workers (pydantic-settings, environment prefix
``BCCMESH_``): limits, storage, queue, and the fault tolerance of workers and reapers.

Every field starts from a named constant of ``jobs.defaults``; e.g. ``BCCMESH_MAX_VOXELS=1e8``.
"""
from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import Optional

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict

from jobs import defaults as d


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="BCCMESH_", extra="ignore")

    redis_url: Optional[str] = Field(
        None, description="redis:// or unix:// URL of the queue. Unset: `bccmesh serve` starts a "
        "private redis-server under the storage folder.")
    storage_dir: Path = Field(Path(d.STORAGE_DIR), description="Folder shared by API and workers.")
    api_keys_file: Optional[Path] = Field(
        None, description="Lines `owner:sha256hex-of-key`. Unset: open mode, one local owner.")

    max_upload_bytes: int = Field(d.MAX_UPLOAD_BYTES, ge=1)
    max_voxels: int = Field(d.MAX_VOXELS, ge=1)
    max_tets: int = Field(d.MAX_TETS, ge=1)
    max_active_jobs_per_owner: int = Field(d.MAX_ACTIVE_JOBS_PER_OWNER, ge=1)
    job_timeout_s: int = Field(d.JOB_TIMEOUT_S, ge=1)
    retention_hours: float = Field(d.RETENTION_HOURS, gt=0)
    retention_sweep_s: float = Field(d.RETENTION_SWEEP_S, gt=0)
    result_ttl_s: int = Field(d.RQ_RESULT_TTL_S, ge=1)
    failure_ttl_s: int = Field(d.RQ_FAILURE_TTL_S, ge=1)
    progress_interval_s: float = Field(d.PROGRESS_INTERVAL_S, gt=0)
    heartbeat_s: float = Field(d.HEARTBEAT_S, gt=0)
    queue_name: str = Field(d.QUEUE_NAME)
    header_timeout_s: float = Field(
        d.HEADER_TIMEOUT_S, gt=0, description="Seconds a client may take to send a request's "
        "line and headers (`bccmesh serve`); then 408 and the connection is closed.")
    body_idle_timeout_s: float = Field(
        d.BODY_IDLE_TIMEOUT_S, gt=0, description="Seconds a request body may pause before the "
        "request is dropped with 408.")
    admin_owners: str = Field(
        "", description="Comma-separated owners of the API keys file who may read /metrics "
        "(every owner's numbers). Without a keys file /metrics is open, like the API.")
    api_workers: int = Field(d.API_WORKERS, ge=1, description="API processes that `bccmesh "
                             "serve` runs on its port (`--api-workers`).")
    lost_after_s: float = Field(d.LOST_AFTER_S, gt=0, description="Seconds a running job may "
                                "go without a heartbeat before the reaper takes its worker for lost.")
    reaper_interval_s: float = Field(d.REAPER_INTERVAL_S, gt=0, description="Seconds between two "
                                     "reaps of each worker and API process.")
    shutdown_grace_s: float = Field(d.SHUTDOWN_GRACE_S, ge=0, description="Seconds SIGTERM "
                                    "waits for the running job (worker) or the requests in "
                                    "flight (API).")
    timeout_grace_s: float = Field(d.TIMEOUT_GRACE_S, ge=0, description="Seconds after its time "
                                   "limit a work horse deaf to SIGALRM is killed.")
    worker_ttl_s: int = Field(d.WORKER_TTL_S, ge=1, description="RQ worker registration TTL; "
                              "bounds the blocking dequeue.")
    worker_extra_tasks: str = Field(
        "", description="Comma-separated dotted names of job functions a worker may run besides "
        f"{d.JOB_FUNCTION} (test fixtures, e.g. a job that aborts its work horse).")

    @property
    def jobs_dir(self) -> Path:
        return self.storage_dir / "jobs"

    @property
    def admins(self) -> frozenset[str]:
        return frozenset(o.strip() for o in self.admin_owners.split(",") if o.strip())

    @property
    def allowed_tasks(self) -> frozenset[str]:
        extra = {t.strip() for t in self.worker_extra_tasks.split(",") if t.strip()}
        return frozenset({d.JOB_FUNCTION} | extra)


@lru_cache(maxsize=1)
def get_settings() -> Settings:
    return Settings()
