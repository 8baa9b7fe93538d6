"""The worker process around :class:`worker.bccworker.BccWorker` (what the worker does with
each job and its horse is told there): ``run_worker`` imports the mesher once for all horses,
runs the process's reaper (jobs.reaper), and keeps a worker going as long as it takes:

* Redis unreachable: the worker waits with exponential backoff and carries on when it is back,
  under its own name (its registration, kept by Redis' append-only file, is taken over); a job
  whose horse was stopped during the outage is handed back to the queue on reconnection;
* SIGTERM/SIGINT between two RQ work loops (while reconnecting) just stops;
* logs: JSON lines with the job id (worker.logs).
"""
from __future__ import annotations

import logging
import os
import signal
import time

import redis
from rq.exceptions import StopRequested
from rq.serializers import JSONSerializer

from jobs import defaults as d
from jobs.queue import connect
from jobs.reaper import requeue, start_reaper
from jobs.settings import Settings, get_settings

from . import logs
from .bccworker import BccWorker, JobBindingQueue, NameTaken, stop_requested

log = logging.getLogger("bccmesh.worker")


def _preload() -> None:
    """Import the mesher once in the worker, so that each forked work horse starts with it
    loaded (instead of importing numpy, meshio and the core anew for every job)."""
    import importlib

    try:
        import mesher

        for name in ("mesher._core", "mesher.io", "mesher.io.readers", "mesher.io.writers",
                     "mesher.api", "mesher.domain", "mesher.csg", "mesher.stats", "mesher.channel",
                     "meshio", "worker.tasks"):
            try:
                importlib.import_module(name)
            except ImportError:
                pass
        for attr in ("generate", "write_mesh", "compute_stats"):  # lazy attributes
            getattr(mesher, attr, None)
    except ImportError as exc:  # a worker without the core fails its jobs, visibly
        log.error("the mesher cannot be imported: %s", exc)


def run_worker(settings: Settings | None = None, *,
               name: str | None = None, burst: bool = False, max_jobs: int | None = None,
               log_level: str = "INFO") -> int:
    """Run one worker until SIGTERM/SIGINT (with ``burst``: until the queue is empty; with
    ``max_jobs``: after that many jobs), reconnecting to Redis as often as it takes, and reaping
    the jobs of vanished workers in the background. Returns the exit status."""
    settings = settings or get_settings()
    if not settings.redis_url:
        raise SystemExit("bccmesh worker: BCCMESH_REDIS_URL is not set")
    logs.configure(log_level)
    _preload()
    stop = {"requested": False}

    def on_signal(signum, frame):  # between RQ work loops (while reconnecting): just stop
        stop["requested"] = True

    reaper = start_reaper(settings)
    wait = 0.5
    hand_back: str | None = None
    try:
        while not stop["requested"]:
            signal.signal(signal.SIGTERM, on_signal)
            signal.signal(signal.SIGINT, on_signal)
            worker = None
            try:
                # no read timeout: RQ blocks in BLPOP up to the worker TTL and sets its own
                conn = connect(settings.redis_url, socket_timeout=None)
                conn.ping()
                if hand_back is not None:
                    requeue(conn, hand_back, reason="its worker lost Redis while it ran",
                            count_loss=False, expect_worker=name)
                    hand_back = None
                worker = BccWorker(
                    [JobBindingQueue(settings.queue_name, connection=conn,
                                     serializer=JSONSerializer)],
                    connection=conn, name=name, settings=settings)
                name = worker.name  # the same name again after a reconnection
                logs.bind_worker(worker.name)
                wait = 0.5
                worker.work(burst=burst, logging_level=log_level, max_jobs=max_jobs)
                if stop_requested(worker) or burst or max_jobs is not None:
                    return 0
                log.warning("worker loop ended (Redis trouble); reconnecting")
            except StopRequested:
                return 0
            except NameTaken as exc:
                log.error("bccmesh worker: %s", exc)
                return 2
            except (redis.exceptions.ConnectionError, redis.exceptions.TimeoutError,
                    redis.exceptions.BusyLoadingError, OSError) as exc:
                log.warning("Redis unreachable (%s); retrying in %.1f s", exc, wait)
            if worker is not None and worker.job_to_hand_back is not None:
                hand_back, worker.job_to_hand_back = worker.job_to_hand_back, None
            if worker is not None and stop_requested(worker):
                return 0
            deadline = time.monotonic() + wait
            while not stop["requested"] and time.monotonic() < deadline:
                time.sleep(0.1)
            wait = min(wait * 2, d.MAX_RECONNECT_WAIT_S)
        return 0
    finally:
        reaper.stop()
        logs.bind_worker(None)


def main(argv: list[str] | None = None) -> int:
    """``python -m worker.supervisor [--burst] [--name NAME]``: one worker, settings from env."""
    import argparse

    parser = argparse.ArgumentParser(prog="python -m worker.supervisor", description=main.__doc__)
    parser.add_argument("--burst", action="store_true", help="quit when the queue is empty")
    parser.add_argument("--name", help="worker name (default: host.pid.random)")
    parser.add_argument("--log-level", default=os.environ.get("BCCMESH_LOG_LEVEL", "INFO"))
    args = parser.parse_args(argv)
    return run_worker(name=args.name, burst=args.burst, log_level=args.log_level)


if __name__ == "__main__":
    raise SystemExit(main())
