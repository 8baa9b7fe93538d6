"""Structured logs of the worker: one JSON object per line on stderr, and every line written while
a job runs carries that job's id (in the worker process that watches the job and in the work horse
that runs it), so `grep '"job_id": "ID"'` over the logs of all machines gives one job's story.

    {"ts": "2026-12-12T10:41:35.123Z", "level": "INFO", "logger": "rq.worker", "pid": 41,
     "worker": "host.41.ab12", "job_id": "5f0c...", "message": "..."}
"""
from __future__ import annotations

import json
import logging
import os
import re
import sys
import time
from typing import Any

#: What the worker is doing right now; read by every log record. A plain module variable (not a
#: contextvar): the work horse is a fork of the worker and inherits it as it was at the fork.
_context: dict[str, Any] = {"job_id": None, "worker": None}

_ANSI = re.compile(r"\x1b\[[0-9;]*m")


def bind_job(job_id: str | None) -> None:
    """Mark the lines logged from now on as belonging to job ``job_id`` (None: no job)."""
    _context["job_id"] = job_id


def bind_worker(name: str | None) -> None:
    _context["worker"] = name


def current_job_id() -> str | None:
    return _context["job_id"]


class JsonFormatter(logging.Formatter):
    """One JSON object per record; a traceback goes into ``exc`` as text of the same line."""

    def format(self, record: logging.LogRecord) -> str:
        ts = time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(record.created))
        entry: dict[str, Any] = {
            "ts": f"{ts}.{int(record.msecs):03d}Z",
            "level": record.levelname,
            "logger": record.name,
            "pid": record.process or os.getpid(),
            "worker": getattr(record, "worker", None) or _context["worker"],
            "job_id": getattr(record, "job_id", None) or _context["job_id"],
            "message": _ANSI.sub("", record.getMessage()),
        }
        if record.exc_info:
            entry["exc"] = self.formatException(record.exc_info)
        return json.dumps(entry, default=str)


def configure(level: str | int = "INFO", stream=None) -> logging.Handler:
    """Send every log record of this process (ours, RQ's, the mesher's) as JSON lines to
    ``stream`` (stderr). RQ adds no handler of its own when the root logger has one."""
    handler = logging.StreamHandler(stream or sys.stderr)
    handler.setFormatter(JsonFormatter())
    root = logging.getLogger()
    for old in list(root.handlers):
        root.removeHandler(old)
    root.addHandler(handler)
    root.setLevel(level)
    logging.captureWarnings(True)  # warnings too, as JSON lines with the job id
    for name in ("rq.worker", "rq.job", "rq.queue", "rq.registry"):
        lg = logging.getLogger(name)
        for old in list(lg.handlers):
            lg.removeHandler(old)
        lg.propagate = True
    return handler
