"""Prometheus metrics of the service at ``GET /metrics``: HTTP requests by route template and
status (counted in this API process), and, read from Redis at each scrape so that every API
replica tells the same story: queue length, jobs by state, workers, and how jobs ended, how long
they ran and how large their meshes were (added by the workers, jobs.metrics).

    app.add_middleware(metrics.MetricsMiddleware)
    app.include_router(metrics.router_for(get_redis))    # get_redis() -> redis.Redis

When Redis is unreachable the scrape still answers, with ``bccmesh_redis_up 0``.
"""
from __future__ import annotations

import logging
import time
from typing import Callable

import redis
from fastapi import APIRouter, Depends
from fastapi.responses import Response
from prometheus_client import CONTENT_TYPE_LATEST, CollectorRegistry, Counter, Histogram
from prometheus_client import generate_latest
from prometheus_client.core import (CounterMetricFamily, GaugeMetricFamily,
                                    HistogramMetricFamily)

from jobs import metrics as jobmetrics

from .deps import require_admin

log = logging.getLogger("bccmesh.metrics")

QUEUE_KEY = "rq:queue:bccmesh"
JOB_KEY_PATTERN = "bccmesh:job:*"
JOB_STATES = ("queued", "running", "succeeded", "failed", "canceled")
#: route label of requests that matched no route (keeps the label set bounded)
UNMATCHED = "<unmatched>"

REGISTRY = CollectorRegistry(auto_describe=True)
HTTP_REQUESTS = Counter("bccmesh_http_requests_total", "HTTP requests answered, by route "
                        "template and status", ["method", "route", "status"], registry=REGISTRY)
HTTP_DURATION = Histogram("bccmesh_http_request_duration_seconds", "HTTP request handling time",
                          ["method", "route"], registry=REGISTRY,
                          buckets=(0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1, 2.5, 5, 10, 30))


class MetricsMiddleware:
    """Pure ASGI middleware (streams pass through untouched): counts each response by the
    template of the route that served it (``/v1/jobs/{job_id}``), never the raw path."""

    def __init__(self, app):
        self.app = app
        # (method, route, status) -> its counter and histogram children: the metrics' own
        # labels() lookup (under a lock) cost more than the rest of this layer
        self._children: dict[tuple, tuple] = {}

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        start = time.perf_counter()
        status = {"code": 500}

        async def send_wrapper(message):
            if message["type"] == "http.response.start":
                status["code"] = message["status"]
            await send(message)

        try:
            await self.app(scope, receive, send_wrapper)
        finally:
            route = scope.get("route")
            template = getattr(route, "path_format", None) or getattr(route, "path", None)
            template = template or UNMATCHED
            key = (scope.get("method", ""), template, status["code"])
            children = self._children.get(key)
            if children is None:
                children = self._children[key] = (
                    HTTP_REQUESTS.labels(key[0], template, str(key[2])),
                    HTTP_DURATION.labels(key[0], template))
            children[0].inc()
            children[1].observe(time.perf_counter() - start)


class RedisCollector:
    """Collected at scrape time from Redis (the shared truth of all API and worker processes)."""

    def __init__(self, get_redis: Callable[[], redis.Redis]):
        self.get_redis = get_redis

    def describe(self):
        return []

    def collect(self):
        up = GaugeMetricFamily("bccmesh_redis_up", "1 when Redis answered this scrape")
        try:
            conn = self.get_redis()
            families = list(self._collect(conn))
        except redis.exceptions.RedisError as exc:
            log.warning("metrics: Redis unreachable: %s", exc)
            up.add_metric([], 0)
            yield up
            return
        up.add_metric([], 1)
        yield up
        yield from families

    def _collect(self, conn: redis.Redis):
        queue = GaugeMetricFamily("bccmesh_queue_length", "Jobs waiting in the RQ queue")
        queue.add_metric([], conn.llen(QUEUE_KEY))
        yield queue

        counts = dict.fromkeys(JOB_STATES, 0)
        keys = [k for k in conn.scan_iter(match=JOB_KEY_PATTERN, count=1000, _type="HASH")
                if (k.decode() if isinstance(k, bytes) else k).count(":") == 2]
        with conn.pipeline(transaction=False) as pipe:
            for k in keys:
                pipe.hget(k, "status")
            for status in pipe.execute() if keys else []:
                status = status.decode() if isinstance(status, bytes) else status
                if status in counts:
                    counts[status] += 1
        jobs = GaugeMetricFamily("bccmesh_jobs", "Job records by state", labels=["state"])
        for state, n in counts.items():
            jobs.add_metric([state], n)
        yield jobs

        workers = GaugeMetricFamily("bccmesh_workers", "Registered RQ workers")
        workers.add_metric([], conn.scard("rq:workers:bccmesh"))
        yield workers

        stored = jobmetrics.read(conn)
        finished = CounterMetricFamily("bccmesh_jobs_finished", "Jobs that reached a final "
                                       "state, by state and error class",
                                       labels=["state", "error_class"])
        for (status, error_class), n in sorted(stored["finished"].items()):
            finished.add_metric([status, error_class], n)
        yield finished

        helps = {"job_duration_seconds": ("Wall time of finished jobs", "state"),
                 "mesh_tets": ("Tetrahedra of finished meshes", None),
                 "mesh_nodes": ("Nodes of finished meshes", None)}
        for name, (help_text, label_name) in helps.items():
            fam = HistogramMetricFamily(f"bccmesh_{name}", help_text,
                                        labels=[label_name] if label_name else None)
            for label, entry in sorted(stored["hist"].get(name, {}).items()):
                fam.add_metric([label] if label_name else [], entry["buckets"], entry["sum"])
            yield fam


def router_for(get_redis: Callable[[], redis.Redis]) -> APIRouter:
    """The ``/metrics`` route, reading Redis through ``get_redis``."""
    REGISTRY_REDIS = CollectorRegistry(auto_describe=False)
    REGISTRY_REDIS.register(RedisCollector(get_redis))
    router = APIRouter()

    # every owner's numbers: for the admins only (service.deps.require_admin)
    @router.get("/metrics", include_in_schema=False, dependencies=[Depends(require_admin)])
    def metrics() -> Response:
        body = generate_latest(REGISTRY) + generate_latest(REGISTRY_REDIS)
        return Response(body, media_type=CONTENT_TYPE_LATEST)

    return router


def install(app) -> None:
    """Called by service.app.create_app: request metrics and ``/metrics``."""
    app.add_middleware(MetricsMiddleware)
    app.include_router(router_for(lambda: app.state.redis))
