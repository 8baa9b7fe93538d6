"""The FastAPI app factory.

``create_app(settings)`` wires settings, the Redis client, storage and the API keys into
``app.state``, installs the problem handlers (every error is ``application/problem+json``) and
mounts the routers. Extension point for operations: when a module ``service.metrics`` exists,
its ``install(app)`` is called last, so it can add middleware and a ``/metrics`` router. The
app's lifespan runs the API process's reaper (``jobs.reaper.start_reaper``).
"""
from __future__ import annotations

import importlib
import importlib.util
from contextlib import asynccontextmanager
from typing import Callable, Optional

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi
from pydantic.json_schema import models_json_schema

import mesher

from jobs import defaults as d
from jobs import queue as rq_queue
from jobs.reaper import start_reaper
from jobs.settings import Settings
from jobs.storage import Storage

from . import problems, web
from .auth import KeyRing
from . import jobs
from .routes import health
from .routes import jobs as job_routes
from .routes import polling
from .schemas import CsgSubmission, VolumeSubmission

API_VERSION = "1.0.0"
DESCRIPTION = (
    "Tetrahedral meshes of CT scans and CSG shapes (BCC lattice, red-green refinement, boundary "
    "conformity, smoothing). Submit a job, poll it, download the mesh and its statistics. "
    "Errors are RFC 9457 problem details (`application/problem+json`).")

#: Hooks called with the app after the routers are mounted (``install_hook`` adds one).
_hooks: list[Callable[[FastAPI], None]] = []


def install_hook(fn: Callable[[FastAPI], None]) -> Callable[[FastAPI], None]:
    _hooks.append(fn)
    return fn


def _install_metrics(app: FastAPI, metrics) -> None:
    """The operations hook: ``service.metrics`` either has ``install(app)``, or a pure ASGI
    ``MetricsMiddleware`` and ``router_for(get_redis)`` serving ``/metrics``."""
    if hasattr(metrics, "install"):
        metrics.install(app)
        return
    if hasattr(metrics, "MetricsMiddleware"):
        app.add_middleware(metrics.MetricsMiddleware)
    if hasattr(metrics, "router_for"):
        app.include_router(metrics.router_for(lambda: app.state.redis))


def _redis_for(settings: Settings):
    if not settings.redis_url:
        raise RuntimeError("BCCMESH_REDIS_URL is not set (bccmesh serve starts a private Redis)")
    # a bounded read and connect, so that a dead Redis is a 503, never a hung request
    return rq_queue.connect(settings.redis_url, socket_timeout=d.REDIS_SOCKET_TIMEOUT_S,
                            connect_timeout=d.REDIS_SOCKET_TIMEOUT_S)


def create_app(settings: Optional[Settings] = None, *, redis_client=None) -> FastAPI:
    settings = settings or Settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        # The API reaps the jobs of vanished workers too, so that none stays running when no
        # worker is left (jobs.reaper; a Redis lock keeps it to one sweeper at a time).
        reaper = start_reaper(settings) if settings.redis_url else None
        try:
            yield
            await jobs.drain_submissions()
            jobs.stop_helper()
            try:
                app.state.redis.close()
            except Exception:
                pass
        finally:
            if reaper is not None:
                reaper.stop()

    app = FastAPI(title="bccmesh", version=API_VERSION, description=DESCRIPTION,
                  lifespan=lifespan, openapi_url="/openapi.json", docs_url=None,
                  redoc_url=None)  # web.install serves both pages with local assets
    app.state.settings = settings
    app.state.storage = Storage(settings.storage_dir)
    app.state.keyring = KeyRing(settings.api_keys_file)
    if redis_client is None and settings.redis_url:
        redis_client = _redis_for(settings)
    app.state.redis = redis_client
    problems.install(app)
    app.include_router(health.router)
    app.include_router(job_routes.router)
    # the polled reads before FastAPI's routing (added first: the metrics layer wraps it)
    app.add_middleware(polling.PollingReads, api=app, routes=job_routes.router.routes)
    web.install(app)

    if importlib.util.find_spec("service.metrics") is not None:
        _install_metrics(app, importlib.import_module("service.metrics"))
    for hook in _hooks:
        hook(app)

    def openapi() -> dict:
        if app.openapi_schema:
            return app.openapi_schema
        spec = get_openapi(title=app.title, version=app.version, description=app.description,
                           routes=app.routes)
        _, defs = models_json_schema(
            [(CsgSubmission, "validation"), (VolumeSubmission, "validation"),
             (problems.ProblemModel, "validation")],
            ref_template="#/components/schemas/{model}")
        spec.setdefault("components", {}).setdefault("schemas", {}).update(defs.get("$defs", {}))
        _problem_responses(spec)
        spec["info"]["x-bccmesh-version"] = mesher.__version__
        app.openapi_schema = spec
        return spec

    app.openapi = openapi
    return app


def _problem_responses(spec: dict) -> None:
    """FastAPI documents its own 422 body; ours is a problem object like every other error."""
    problem = {problems.MEDIA_TYPE: {"schema": {"$ref": "#/components/schemas/ProblemModel"}}}
    for ops in spec.get("paths", {}).values():
        for op in ops.values():
            r422 = op.get("responses", {}).get("422")
            if r422 is not None:
                r422["content"] = problem
                if r422.get("description") == "Validation Error":
                    r422["description"] = "Invalid input, naming the field"
    for name in ("HTTPValidationError", "ValidationError"):
        spec.get("components", {}).get("schemas", {}).pop(name, None)


def app_from_env() -> FastAPI:
    """uvicorn factory: ``uvicorn --factory service.app:app_from_env``."""
    return create_app(Settings())
