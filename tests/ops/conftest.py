"""Fixtures of the ops tests: a private redis-server (free port, append-only file in a tmp dir)."""
from __future__ import annotations

import pytest

from tests.ops.redisproc import RedisServer


@pytest.fixture
def redis_server(tmp_path):
    server = RedisServer(tmp_path / "redis").start()
    try:
        yield server
    finally:
        server.stop()
