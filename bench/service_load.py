"""Load bench of the service's reads: status (`GET /v1/jobs/{id}`) and list (`GET /v1/jobs?limit=100`).

    .venv/bin/python bench/service_load.py                      # 1 and 2 API processes, 20 clients
    .venv/bin/python bench/service_load.py --api-workers 2 --users 50 --seconds 30

For each number of API processes it starts a private redis-server and `bccmesh serve --workers 0
--api-workers N` on free ports, stores ``--jobs`` job records of one owner (as the API does,
jobs.records), and runs locust headless (`bench/locustfile_status.py`, ``--users`` clients
without think time) once per kind of read. It reports requests per second, p50 and p99 latency
(locust's figures), failures, the Redis commands per request (``INFO commandstats`` before and
after), the API processes' CPU time per request (which the machine's other load changes less
than the rate), and locust's and Redis' CPU time per request, the rest of what one request
takes of the machine's cores. Results: ``--out``/service_load.json and .md. Locust and the service share the machine,
so the figures are those of a machine that also runs its own load generator.
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import resource
import secrets
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from datetime import datetime, timezone
from pathlib import Path

import httpx2
import psutil
import redis

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from service.auth import hash_key  # noqa: E402
from service.cli import start_private_redis  # noqa: E402
from jobs import records  # noqa: E402

OWNER = "bench"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]



def seed(conn: redis.Redis, n: int) -> str:
    """n job records of the bench owner, the newest running with progress (the job a client
    polls); returns its id."""
    opts = {"h_max": 0.2, "h_min": 0.05, "material": "inside", "max_tets": 3_000_000}
    ids = []
    for i in range(n):
        rec = records.JobRecord(id=secrets.token_hex(16), owner=OWNER, options=opts,
                                input_kind="csg", input_name="csg.json", input_file="input.json",
                                estimated_tets=120_000, timeout_s=600)
        records.create(conn, rec)
        ids.append(rec.id)
        time.sleep(0.001)  # distinct created_at: the list's order is defined
    records.transition(conn, ids[-1], records.RUNNING, started_at=records.now_iso(),
                       heartbeat_at=records.now_iso(), progress_stage="refine",
                       progress_fraction=0.4, worker="bench", increment_attempts=True)
    return ids[-1]


def command_calls(conn: redis.Redis) -> dict[str, int]:
    """Calls per command so far (``INFO commandstats``; a script's own calls count too)."""
    return {k.removeprefix("cmdstat_").upper(): v["calls"]
            for k, v in conn.info("commandstats").items() if k != "cmdstat_info"}


def per_request(before: dict, after: dict, served: int) -> dict[str, float]:
    """The commands of a run per request, the rare ones (the reaper's sweeps) left out."""
    out = {k: (n - before.get(k, 0)) / served for k, n in after.items()}
    return {k: round(v, 2) for k, v in sorted(out.items(), key=lambda kv: -kv[1]) if v >= 0.05}


def start_api(workdir: Path, redis_url: str, keys_file: Path, api_workers: int):
    port = free_port()
    env = {k: v for k, v in os.environ.items() if not k.startswith("BCCMESH_")}
    env.update(BCCMESH_REDIS_URL=redis_url, BCCMESH_STORAGE_DIR=str(workdir / "storage"),
               BCCMESH_API_KEYS_FILE=str(keys_file), PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1")
    log = open(workdir / f"api-{api_workers}.log", "ab")
    proc = subprocess.Popen(
        [str(Path(sys.executable).with_name("bccmesh")), "serve", "--workers", "0",
         "--api-workers", str(api_workers), "--host", "127.0.0.1", "--port", str(port),
         "--log-level", "warning"], env=env, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT,
        stdin=subprocess.DEVNULL)
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 60
    while True:
        try:
            if httpx2.get(url + "/healthz", timeout=1).status_code == 200:
                return proc, url
        except httpx2.HTTPError:
            pass
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            raise SystemExit("service_load: the API did not start; see "
                             f"{workdir / f'api-{api_workers}.log'}")
        time.sleep(0.2)


def cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of a process and its children (the API's uvicorn processes)."""
    procs = [psutil.Process(pid)]
    procs += procs[0].children(recursive=True)
    total = 0.0
    for p in procs:
        try:
            t = p.cpu_times()
            total += t.user + t.system
        except psutil.NoSuchProcess:
            pass
    return total


def run_locust(url: str, key: str, job: str, read: str, users: int, seconds: int,
               prefix: Path) -> dict:
    env = dict(os.environ, BCCMESH_BENCH_KEY=key, BCCMESH_BENCH_JOB=job, BCCMESH_BENCH_READ=read)
    cmd = [str(Path(sys.executable).with_name("locust")), "-f",
           str(ROOT / "bench" / "locustfile_status.py"), "--headless", "--users", str(users),
           "--spawn-rate", str(users), "--run-time", f"{seconds}s", "--host", url, "--csv",
           str(prefix), "--only-summary", "--loglevel", "WARNING"]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    subprocess.run(cmd, env=env, check=False, stdout=subprocess.DEVNULL,
                   stderr=open(str(prefix) + ".log", "wb"))
    after = resource.getrusage(resource.RUSAGE_CHILDREN)  # locust's, once it has ended
    locust_cpu = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
    with open(f"{prefix}_stats.csv", newline="") as f:
        rows = [r for r in csv.DictReader(f) if r["Name"] != "Aggregated"]
    row = rows[0]
    return {"requests": int(row["Request Count"]), "failures": int(row["Failure Count"]),
            "req_per_s": float(row["Requests/s"]), "p50_ms": float(row["50%"]),
            "p99_ms": float(row["99%"]), "mean_ms": float(row["Average Response Time"]),
            "locust_cpu_s": locust_cpu}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--api-workers", default="1,2",
                    help="comma-separated numbers of API processes to measure (default 1,2)")
    ap.add_argument("--users", type=int, default=20, help="concurrent clients (default 20)")
    ap.add_argument("--seconds", type=int, default=20, help="seconds per run (default 20)")
    ap.add_argument("--jobs", type=int, default=100, help="job records of the owner (default 100)")
    ap.add_argument("--reads", default="status,list", help="status, list or both")
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "service_load")
    args = ap.parse_args(argv)
    if shutil.which("locust", path=str(Path(sys.executable).parent)) is None:
        raise SystemExit("service_load: locust is not installed in this environment "
                         "(.venv/bin/pip install -e '.[loadbench]')")
    args.out.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix="bccmesh-load-"))
    key = "bench-" + secrets.token_hex(16)
    keys_file = work / "api_keys"
    keys_file.write_text(f"{OWNER}:{hash_key(key)}\n")
    (work / "storage" / "jobs").mkdir(parents=True)
    runs = []
    redis_proc, redis_url = start_private_redis(work)  # as `bccmesh serve` starts it
    try:
        conn = redis.Redis.from_url(redis_url)
        job = seed(conn, args.jobs)
        for n in [int(x) for x in args.api_workers.split(",")]:
            api, url = start_api(work, redis_url, keys_file, n)
            try:
                with httpx2.Client(base_url=url, headers={"Authorization": f"Bearer {key}"}) as c:
                    for _ in range(50):  # warm every process: imports, first connections
                        c.get(f"/v1/jobs/{job}").raise_for_status()
                        c.get("/v1/jobs?limit=100").raise_for_status()
                for read in args.reads.split(","):
                    before = command_calls(conn)
                    cpu_before = cpu_seconds(api.pid)
                    redis_before = cpu_seconds(redis_proc.pid)
                    load_before = os.getloadavg()
                    figures = run_locust(url, key, job, read, args.users, args.seconds,
                                         work / f"locust-{n}-{read}")
                    served = max(1, figures["requests"])
                    figures["redis_commands_per_request"] = per_request(
                        before, command_calls(conn), served)
                    # what the machine's load does not change: the API's CPU time per request,
                    # and the reads one fully available core would serve at that cost
                    cpu_ms = 1000 * (cpu_seconds(api.pid) - cpu_before) / served
                    figures["api_cpu_ms_per_request"] = round(cpu_ms, 3)
                    figures["req_per_api_core_s"] = round(1000 / cpu_ms) if cpu_ms > 0 else None
                    # the load generator's and Redis' share of the same cores: with the API's,
                    # the CPU time one request takes of this machine
                    figures["locust_cpu_ms_per_request"] = round(
                        1000 * figures.pop("locust_cpu_s") / served, 3)
                    figures["redis_cpu_ms_per_request"] = round(
                        1000 * (cpu_seconds(redis_proc.pid) - redis_before) / served, 3)
                    figures.update(read=read, api_workers=n, users=args.users,
                                   seconds=args.seconds, loadavg_before=load_before,
                                   loadavg_after=os.getloadavg())
                    runs.append(figures)
                    print(f"{n} API process(es), {read}: {figures['req_per_s']:.0f} req/s, "
                          f"p50 {figures['p50_ms']:.0f} ms, p99 {figures['p99_ms']:.0f} ms, "
                          f"{figures['failures']} failures, "
                          f"Redis per request {figures['redis_commands_per_request']}, "
                          f"{figures['api_cpu_ms_per_request']} ms API CPU/request "
                          f"({figures['req_per_api_core_s']} req per API core-second), "
                          f"locust {figures['locust_cpu_ms_per_request']} ms, "
                          f"Redis {figures['redis_cpu_ms_per_request']} ms, "
                          f"load average {load_before[0]:.1f}",
                          flush=True)
            finally:
                api.terminate()
                try:
                    api.wait(20)
                except subprocess.TimeoutExpired:
                    api.kill()
    finally:
        redis_proc.terminate()
        redis_proc.wait(10)
        shutil.rmtree(work, ignore_errors=True)
    import locust
    meta = {"date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "machine": {"cpus": os.cpu_count(), "processor": platform.processor(),
                        "python": platform.python_version()},
            "locust": locust.__version__, "jobs": args.jobs,
            "command": " ".join([Path(sys.executable).name, *sys.argv])}
    (args.out / "service_load.json").write_text(json.dumps({**meta, "runs": runs}, indent=2))
    lines = [f"# Service reads under load ({meta['date']})", "",
             f"{args.users} locust users without think time, {args.seconds} s per run, "
             f"{args.jobs} jobs of one owner; the load generator runs on the same machine "
             f"({os.cpu_count()} cores).", "",
             "| API processes | read | req/s | p50 ms | p99 ms | failures | Redis commands per "
             "request (a script's own calls included) "
             "| API CPU ms/request | req per API core-second | locust CPU ms/request "
             "| Redis CPU ms/request | load avg before, after |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in runs:
        lines.append(f"| {r['api_workers']} | {r['read']} | {r['req_per_s']:.0f} | "
                     f"{r['p50_ms']:.0f} | {r['p99_ms']:.0f} | {r['failures']} | "
                     + ", ".join(f"{k} {v}" for k, v in r["redis_commands_per_request"].items())
                     + f" | {r['api_cpu_ms_per_request']} | "
                     f"{r['req_per_api_core_s']} | {r['locust_cpu_ms_per_request']} | "
                     f"{r['redis_cpu_ms_per_request']} | {r['loadavg_before'][0]:.1f}, "
                     f"{r['loadavg_after'][0]:.1f} |")
    (args.out / "service_load.md").write_text("\n".join(lines) + "\n")
    print(f"written: {args.out / 'service_load.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
