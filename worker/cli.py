"""``bccmesh worker``: one worker on the ``bccmesh`` queue (worker.bccworker), run by
worker.supervisor: each job in its own forked work horse, Redis outages ridden out, jobs of
vanished workers reaped."""
from __future__ import annotations

import argparse
import sys

from jobs.settings import get_settings


def run(args: argparse.Namespace) -> int:
    from .supervisor import run_worker
    return run_worker(get_settings(), name=args.name, burst=args.burst, max_jobs=args.max_jobs)


def register(subparsers) -> None:
    p = subparsers.add_parser("worker", help="run one RQ worker on the bccmesh queue",
                              description="Runs one worker: each job in its own forked work horse.")
    p.add_argument("--name", default=None, help="worker name (default: host and pid)")
    p.add_argument("--burst", action="store_true", help="exit when the queue is empty")
    p.add_argument("--max-jobs", type=int, default=None, help="exit after this many jobs")
    p.set_defaults(func=run)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="bccmesh worker")
    sub = parser.add_subparsers(dest="command")
    register(sub)
    args = parser.parse_args(["worker", *(sys.argv[1:] if argv is None else argv)])
    return run(args)


if __name__ == "__main__":
    sys.exit(main())
