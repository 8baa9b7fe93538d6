"""Fixtures of the ops tests: a private redis-server (free port, append-only file in a tmp dir)."""
from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import pytest

from tests.support.procs import RedisServer, write_keys_file
from tests.support.specs import SPHERE  # noqa: F401  (the ops tests import it from here)


@pytest.fixture
def workdir():
    """A private folder per test (pytest's numbered tmp folders are pruned by the other pytest
    runs on this machine, even while our processes still use them)."""
    path = Path(tempfile.mkdtemp(prefix="bccmesh-ops-"))
    yield path
    shutil.rmtree(path, ignore_errors=True)


@pytest.fixture
def redis_server(workdir):
    server = RedisServer(workdir / "redis").start()
    try:
        yield server
    finally:
        server.stop()


#: the fixture owners and their API keys (their SHA-256 go into the keys file)
KEYS = {"ops": "ops-fixture-key-0123456789", "fuzz": "fuzz-fixture-key-9876543210"}

#: options of tiny CSG jobs (~100 tets, tens of milliseconds in the core)
TINY = {"h_max": 0.5, "h_min": 0.25}


@pytest.fixture
def keys_file(workdir):
    return write_keys_file(workdir / "api_keys", KEYS)


@pytest.fixture
def workers(redis_server, workdir):
    from tests.ops.procs import start_worker

    started = []

    def start(name: str, **env):
        w = start_worker(redis_server.url, workdir, name, **env)
        started.append(w)
        return w

    yield start
    for w in started:
        w.stop()


@pytest.fixture
def api(redis_server, workdir, keys_file):
    from tests.ops.procs import start_api

    started = []

    def start(**env):
        a = start_api(redis_server.url, workdir, keys_file, **env)
        started.append(a)
        return a

    yield start
    for a in started:
        a.stop()
