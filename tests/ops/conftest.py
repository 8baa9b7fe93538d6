"""Fixtures of the ops tests: a private redis-server (free port, append-only file in a tmp dir)."""
from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import pytest

from tests.ops.redisproc import RedisServer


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

#: tiny CSG jobs (~100 tets, tens of milliseconds in the core)
SPHERE = {"box": {"min": [0, 0, 0], "max": [1, 1, 1]},
          "shape": {"sphere": {"center": [0.5, 0.5, 0.5], "radius": 0.3}}}
TINY = {"h_max": 0.5, "h_min": 0.25}


@pytest.fixture
def keys_file(workdir):
    import hashlib

    p = workdir / "api_keys"
    p.write_text("".join(f"{o}:{hashlib.sha256(k.encode()).hexdigest()}\n"
                         for o, k in KEYS.items()))
    return p


@pytest.fixture
def workers(redis_server, workdir):
    from tests.ops.procs import WorkerProc

    started = []

    def start(name: str, **env):
        w = WorkerProc(redis_server.url, workdir, name, **env)
        started.append(w)
        return w

    yield start
    for w in started:
        w.stop()


@pytest.fixture
def api(redis_server, workdir, keys_file):
    from tests.ops.procs import ApiProc

    started = []

    def start(**env):
        a = ApiProc(redis_server.url, workdir, keys_file, **env).start()
        started.append(a)
        return a

    yield start
    for a in started:
        a.stop()
