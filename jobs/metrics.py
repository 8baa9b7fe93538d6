"""Job metrics shared by all workers through Redis: how jobs ended, how long they ran, how big
their meshes were. Workers add each finished job here; the API's /metrics (service.metrics)
exposes the sums as Prometheus counters and histograms, so one scrape sees every machine.

Keys (plain hashes, no TTL): ``bccmesh:metrics:finished`` (field ``status|error_class`` -> count),
``bccmesh:metrics:hist:{name}`` (fields ``{label}|{le}`` cumulative bucket counts, ``{label}|sum``,
``{label}|count``).
"""
from __future__ import annotations

import json
import math
from datetime import datetime
from pathlib import Path

import redis

FINISHED_KEY = "bccmesh:metrics:finished"
HIST_KEY = "bccmesh:metrics:hist:{name}"

#: histogram buckets (upper bounds); +Inf is implied
HISTOGRAMS: dict[str, tuple[float, ...]] = {
    # wall time from start to end of a job, seconds
    "job_duration_seconds": (0.1, 0.25, 0.5, 1, 2.5, 5, 10, 30, 60, 120, 300, 600, 1800, 3600),
    # tetrahedra / nodes of a finished mesh
    "mesh_tets": (1e2, 1e3, 1e4, 3e4, 1e5, 3e5, 1e6, 3e6, 1e7, 3e7, 1e8),
    "mesh_nodes": (1e2, 1e3, 1e4, 3e4, 1e5, 3e5, 1e6, 3e6, 1e7, 3e7),
}


def _le(bound: float) -> str:
    return "+Inf" if math.isinf(bound) else repr(float(bound))


def observe(pipe, name: str, label: str, value: float) -> None:
    """Add one observation to histogram ``name`` (cumulative buckets, like Prometheus)."""
    key = HIST_KEY.format(name=name)
    for bound in HISTOGRAMS[name] + (math.inf,):
        if value <= bound:
            pipe.hincrby(key, f"{label}|{_le(bound)}", 1)
    pipe.hincrbyfloat(key, f"{label}|sum", float(value))
    pipe.hincrby(key, f"{label}|count", 1)


def _time(value) -> datetime | None:
    if not value:
        return None
    try:
        return datetime.fromisoformat(str(value).replace("Z", "+00:00"))
    except ValueError:
        return None


def record_finished(conn: redis.Redis, rec: dict, storage_dir: str | Path | None = None) -> None:
    """Count a job that reached a final state; ``rec`` is its record (str -> str)."""
    status = rec.get("status")
    if status not in ("succeeded", "failed", "canceled"):
        return
    error_class = ""
    if status == "failed":
        try:
            error_class = json.loads(rec.get("error") or "{}").get("error_class", "")
        except (ValueError, AttributeError):
            error_class = ""
    with conn.pipeline(transaction=False) as pipe:
        pipe.hincrby(FINISHED_KEY, f"{status}|{error_class}", 1)
        start, end = _time(rec.get("started_at")), _time(rec.get("finished_at"))
        if start and end and end >= start:
            observe(pipe, "job_duration_seconds", status, (end - start).total_seconds())
        if status == "succeeded" and storage_dir:
            stats = Path(storage_dir) / "jobs" / str(rec.get("id")) / "stats.json"
            try:
                data = json.loads(stats.read_text())
                observe(pipe, "mesh_tets", "", float(data["n_tets"]))
                observe(pipe, "mesh_nodes", "", float(data["n_nodes"]))
            except (OSError, ValueError, KeyError, TypeError):
                pass
        pipe.execute()


def read(conn: redis.Redis) -> dict:
    """Everything stored, decoded: {"finished": {(status, error_class): n},
    "hist": {name: {label: {"buckets": [(le, n)], "sum": s, "count": n}}}}."""
    out: dict = {"finished": {}, "hist": {}}
    with conn.pipeline(transaction=False) as pipe:
        pipe.hgetall(FINISHED_KEY)
        for name in HISTOGRAMS:
            pipe.hgetall(HIST_KEY.format(name=name))
        finished, *hists = pipe.execute()
    for field, n in finished.items():
        field = field.decode() if isinstance(field, bytes) else field
        status, _, error_class = field.partition("|")
        out["finished"][(status, error_class)] = int(n)
    for name, raw in zip(HISTOGRAMS, hists):
        labels: dict[str, dict] = {}
        for field, v in raw.items():
            field = field.decode() if isinstance(field, bytes) else field
            label, _, part = field.rpartition("|")
            entry = labels.setdefault(label, {"buckets": {}, "sum": 0.0, "count": 0})
            if part == "sum":
                entry["sum"] = float(v)
            elif part == "count":
                entry["count"] = int(v)
            else:
                entry["buckets"][part] = int(v)
        for label, entry in labels.items():
            bounds = [_le(b) for b in HISTOGRAMS[name]] + ["+Inf"]
            entry["buckets"] = [(le, entry["buckets"].get(le, 0)) for le in bounds]
        out["hist"][name] = labels
    return out
