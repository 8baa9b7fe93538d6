"""When a worker may take over the RQ registration of its name (worker.bccworker.stale_registration):
the rule for registrations the real-process tests cannot make (other hosts, old heartbeats)."""
from __future__ import annotations

import os
import subprocess
import sys
from datetime import datetime, timedelta, timezone

from worker.bccworker import stale_registration

NOW = datetime(2026, 12, 23, 21, 0, tzinfo=timezone.utc)


def _reg(host: str, pid: int, beat_age_s: float) -> dict:
    beat = (NOW - timedelta(seconds=beat_age_s)).strftime("%Y-%m-%dT%H:%M:%S.%fZ")
    return {b"hostname": host.encode(), b"pid": str(pid).encode(), b"last_heartbeat": beat.encode()}


def test_a_live_worker_elsewhere_keeps_its_name_until_its_heartbeat_is_older_than_the_ttl():
    assert stale_registration(_reg("other-host", 4242, 30), hostname="here", pid=1, ttl_s=60,
                              now=NOW) is None
    why = stale_registration(_reg("other-host", 4242, 61), hostname="here", pid=1, ttl_s=60,
                             now=NOW)
    assert why == "its last heartbeat is 61 s old"


def test_this_process_and_dead_processes_of_this_host_give_the_name_up():
    me = os.getpid()
    assert stale_registration(_reg("here", me, 1), hostname="here", pid=me, ttl_s=60,
                              now=NOW) == "it is this process's own earlier registration"
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    assert stale_registration(_reg("here", gone.pid, 1), hostname="here", pid=me, ttl_s=60,
                              now=NOW) == f"its process {gone.pid} on this host is gone"
    alive = os.getppid()
    assert stale_registration(_reg("here", alive, 1), hostname="here", pid=me, ttl_s=60,
                              now=NOW) is None
