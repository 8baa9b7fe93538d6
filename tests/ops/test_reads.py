"""The reads clients poll, against a private redis-server and `bccmesh serve`: one Redis round
trip per status read and per page of the job list (Redis' MONITOR shows every command a client
sends; a script's own commands are marked ``lua``), and several API processes on one port."""
from __future__ import annotations

import secrets
import threading
import time

import httpx2
import psutil
import redis

from tests.ops.conftest import KEYS
from tests.ops.procs import env_for, wait_for
from tests.support.procs import ApiProc
from jobs import records

AUTH = {"Authorization": f"Bearer {KEYS['ops']}"}


def _seed(conn, n: int) -> list[str]:
    ids = []
    for i in range(n):
        rec = records.JobRecord(id=secrets.token_hex(16), owner="ops", options={"h_max": 0.5},
                                input_name="csg.json", input_file="input.json")
        records.create(conn, rec)
        ids.append(rec.id)
        time.sleep(0.002)
    records.transition(conn, ids[0], records.RUNNING, started_at=records.now_iso(),
                       progress_stage="refine", progress_fraction=0.25)
    return ids


class Monitor:
    """The commands clients send to Redis while it runs (MONITOR in a thread)."""

    def __init__(self, url: str):
        self.url = url
        self.conn = redis.Redis.from_url(url)
        self.commands: list[tuple[str, str]] = []
        self._ready = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        with self.conn.monitor() as m:
            self._ready.set()
            for c in m.listen():
                if c["command"].startswith("ECHO ") and "stop-monitor" in c["command"]:
                    return
                self.commands.append((c.get("client_type", ""), c["command"].split(" ")[0]))

    def __enter__(self):
        self._thread.start()
        self._ready.wait(5)
        time.sleep(0.2)
        return self

    def __exit__(self, *exc):
        redis.Redis.from_url(self.url).echo("stop-monitor")
        self._thread.join(5)

    def sent_by_clients(self) -> list[str]:
        return [cmd for kind, cmd in self.commands if kind != "lua" and cmd != "PING"]


def test_one_redis_round_trip_per_status_read_and_per_list_page(redis_server, api):
    conn = redis.Redis.from_url(redis_server.url)
    ids = _seed(conn, 30)
    a = api(BCCMESH_REAPER_INTERVAL_S="3600")  # no sweep among the counted commands
    with httpx2.Client(base_url=a.url, headers=AUTH, timeout=20) as c:
        assert c.get(f"/v1/jobs/{ids[0]}").status_code == 200  # connections made before
        assert c.get("/v1/jobs?limit=20").status_code == 200
        with Monitor(redis_server.url) as mon:
            for _ in range(5):
                got = c.get(f"/v1/jobs/{ids[0]}")
                assert got.status_code == 200
                assert got.json()["progress"] == {"stage": "refine", "fraction": 0.25}
            status_commands = list(mon.sent_by_clients())
            page = c.get("/v1/jobs?limit=20&offset=5").json()
        list_commands = mon.sent_by_clients()[len(status_commands):]
    assert status_commands == ["HGETALL"] * 5
    assert list_commands in (["EVAL"], ["EVALSHA"])
    assert page["total"] == 30 and len(page["items"]) == 20
    assert [j["id"] for j in page["items"]] == ids[::-1][5:25], "newest first"
    assert page["next"] == "/v1/jobs?limit=20&offset=25"


def test_serve_runs_several_api_processes_on_one_port(redis_server, workdir, keys_file):
    conn = redis.Redis.from_url(redis_server.url)
    ids = _seed(conn, 3)
    # the flag wins over the setting
    proc = ApiProc(env_for(redis_server.url, workdir / "storage",
                           BCCMESH_API_KEYS_FILE=str(keys_file), BCCMESH_API_WORKERS="1"),
                   workdir / "api.log", serve=True)
    proc.argv += ["--api-workers", "2"]
    proc.start()
    try:
        def serving_children():
            kids = psutil.Process(proc.pid).children(recursive=True)
            return [k for k in kids if "multiprocessing" in " ".join(k.cmdline())
                    and "resource_tracker" not in " ".join(k.cmdline())]
        wait_for(lambda: len(serving_children()) == 2, 30, "two API processes")
        with httpx2.Client(base_url=proc.url, headers=AUTH, timeout=20) as c:
            for _ in range(20):
                got = c.get(f"/v1/jobs/{ids[0]}")
                assert got.status_code == 200 and got.json()["id"] == ids[0]
    finally:
        proc.stop()
