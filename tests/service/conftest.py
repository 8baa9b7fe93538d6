"""Fixtures of the service tests: one real redis-server, real uvicorn processes and one real RQ
worker. Two API instances share the Redis: ``stack`` (keys for alice and bob, a worker) and
``idle`` (own queue name with no worker, for limits that need jobs to stay queued); ``roomy``
(no worker either, with a 64 MiB upload cap and the default of 8 active jobs per owner)."""
from __future__ import annotations

import json
import shutil
import tempfile
from pathlib import Path

import httpx2
import pytest

from tests.support.procs import ApiProc, RedisServer, WorkerProc, clean_env, write_keys_file

from tests.service.common import KEYS


class Stack:
    def __init__(self, api: ApiProc, storage: Path, redis_proc: RedisServer):
        self.api, self.url, self.storage, self.redis = api, api.url, storage, redis_proc

    def client(self, owner: str | None = "alice", **kw) -> httpx2.Client:
        headers = {"Authorization": f"Bearer {KEYS[owner]}"} if owner else {}
        headers.update(kw.pop("headers", {}))
        return httpx2.Client(base_url=self.url, headers=headers, timeout=30, **kw)


@pytest.fixture(scope="session")
def redis_proc():
    """On a free port of 127.0.0.1, its data in a private folder (pytest's numbered tmp folders
    are pruned by other pytest runs on this machine while the server may still use them)."""
    folder = Path(tempfile.mkdtemp(prefix="bccr-"))
    r = RedisServer(folder, appendfsync="everysec").start()
    yield r
    r.stop()
    shutil.rmtree(folder, ignore_errors=True)


@pytest.fixture(scope="session")
def keys_file(tmp_path_factory) -> Path:
    return write_keys_file(tmp_path_factory.mktemp("keys") / "api_keys.txt", KEYS)


@pytest.fixture(scope="session")
def stack(redis_proc, keys_file, tmp_path_factory):
    base = tmp_path_factory.mktemp("stack")
    storage = base / "storage"
    env = clean_env(dict(redis_url=redis_proc.url, storage_dir=storage, api_keys_file=keys_file,
                         max_upload_bytes=8 << 20, max_voxels=200 ** 3, max_tets=3_000_000,
                         max_active_jobs_per_owner=4, progress_interval_s=0.05,
                         retention_hours=24))
    api = ApiProc(env, base / "api.log").start()
    worker = WorkerProc(env, base / "worker.log").start()
    yield Stack(api, storage, redis_proc)
    worker.stop()
    api.stop()


@pytest.fixture(scope="session")
def idle(redis_proc, keys_file, tmp_path_factory):
    base = tmp_path_factory.mktemp("idle")
    storage = base / "storage"
    env = clean_env(dict(redis_url=redis_proc.url, storage_dir=storage, api_keys_file=keys_file,
                         max_upload_bytes=1 << 20, max_voxels=100 ** 3, max_tets=1_000_000,
                         max_active_jobs_per_owner=2, queue_name="bccmesh-idle"))
    api = ApiProc(env, base / "api.log").start()
    yield Stack(api, storage, redis_proc)
    api.stop()


ROOMY_LIMIT = 8


@pytest.fixture(scope="session")
def roomy(redis_proc, keys_file, tmp_path_factory):
    base = tmp_path_factory.mktemp("roomy")
    env = clean_env(dict(redis_url=redis_proc.url, storage_dir=base / "storage",
                         api_keys_file=keys_file, max_upload_bytes=64 << 20,
                         max_active_jobs_per_owner=ROOMY_LIMIT, queue_name="bccmesh-roomy"))
    api = ApiProc(env, base / "api.log").start()
    yield Stack(api, base / "storage", redis_proc)
    api.stop()
