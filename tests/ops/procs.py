"""Real processes for the ops tests: workers (python -m worker.supervisor), job submission
through the record contract, waiting for states."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

import psutil
from rq import Queue
from rq.serializers import JSONSerializer

ROOT = Path(__file__).resolve().parents[2]

#: small fault-tolerance settings so that the tests see detection within seconds
FAST = {"BCCMESH_HEARTBEAT_S": "1", "BCCMESH_LOST_AFTER_S": "4", "BCCMESH_REAPER_INTERVAL_S": "1",
        "BCCMESH_TIMEOUT_GRACE_S": "1", "BCCMESH_SHUTDOWN_GRACE_S": "30",
        "BCCMESH_PROGRESS_INTERVAL_S": "0.05"}


def env_for(redis_url: str, storage: Path | None = None, **extra: str) -> dict[str, str]:
    from tests.ops.jobs import FIXTURES

    env = {k: v for k, v in os.environ.items() if not k.startswith("BCCMESH_")}
    env.update(FAST)
    env.update({"BCCMESH_REDIS_URL": redis_url, "PYTHONPATH": str(ROOT), "PYTHONUNBUFFERED": "1",
                "BCCMESH_WORKER_EXTRA_TASKS": FIXTURES, "OMP_NUM_THREADS": "1"})
    if storage is not None:
        env["BCCMESH_STORAGE_DIR"] = str(storage)
    env.update(extra)
    return env


class WorkerProc:
    """``bccmesh worker --name NAME`` (as ``python -m worker.cli``, the way ``bccmesh serve``
    starts its workers)."""

    def __init__(self, redis_url: str, logdir: Path, name: str, **env: str):
        self.name = name
        self.log_path = Path(logdir) / f"{name}.log"
        self._log = open(self.log_path, "wb")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "worker.cli", "--name", name], cwd=ROOT,
            env=env_for(redis_url, Path(logdir) / "storage", **env), stdout=self._log,
            stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)

    @property
    def pid(self) -> int:
        return self.proc.pid

    def alive(self) -> bool:
        return self.proc.poll() is None

    def horse_pids(self) -> list[int]:
        try:
            return [c.pid for c in psutil.Process(self.pid).children()]
        except psutil.NoSuchProcess:
            return []

    def log_lines(self) -> list[str]:
        return self.log_path.read_text(errors="replace").splitlines()

    def stop(self) -> None:
        if self.alive():
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                pass
        if self.alive():
            for pid in self.horse_pids():
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
            self.proc.kill()
            self.proc.wait()
        self._log.close()


def _now() -> str:
    return datetime.now(timezone.utc).isoformat().replace("+00:00", "Z")


def submit_fixture(conn, job_id: str, func: str, *args, timeout: int = 60) -> None:
    """A queued job record (worker.records, as the API creates it) whose RQ job runs fixture
    ``func`` instead of worker.tasks.run_job."""
    from worker import records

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


class ApiProc:
    """``bccmesh serve --workers 0`` on a free port: the API alone, as the compose file runs it."""

    def __init__(self, redis_url: str, workdir: Path, keys_file: Path, **env: str):
        from tests.ops.redisproc import free_port

        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.log_path = Path(workdir) / "api.log"
        self.env = env_for(redis_url, Path(workdir) / "storage",
                           BCCMESH_API_KEYS_FILE=str(keys_file), **env)
        self.proc: subprocess.Popen | None = None

    def start(self) -> "ApiProc":
        import httpx

        self._log = open(self.log_path, "ab")
        exe = Path(sys.executable).with_name("bccmesh")
        self.proc = subprocess.Popen(
            [str(exe), "serve", "--workers", "0", "--host", "127.0.0.1", "--port", str(self.port),
             "--log-level", "warning"], cwd=ROOT, env=self.env, stdout=self._log,
            stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
        deadline = time.monotonic() + 30
        while True:
            try:
                if httpx.get(self.url + "/healthz", timeout=1).status_code == 200:
                    return self
            except httpx.HTTPError:
                pass
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError("the API did not start: " + self.log_path.read_text()[-3000:])
            time.sleep(0.1)

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        if self.proc is not None:
            self._log.close()
