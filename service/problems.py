"""RFC 9457 problem details (``application/problem+json``) for every error the API returns.

Routes raise :class:`Problem`; the handlers here turn it, FastAPI's validation errors, Starlette's
HTTP errors (404/405), a Redis outage (503) and anything unexpected (500) into one JSON shape:
``type, title, status, detail`` plus members such as ``field``, ``limit``, ``value``, ``errors``.
A detail never holds a traceback or a server path.
"""
from __future__ import annotations

import logging
from typing import Any, Optional

import redis
from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ConfigDict
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.routing import Match

from jobs import defaults as d
from jobs.storage import storage_trouble

MEDIA_TYPE = "application/problem+json"
TYPE_BASE = "https://bccmesh.example/problems/"
log = logging.getLogger("bccmesh.service")


class ProblemModel(BaseModel):
    """What every error response looks like (for the OpenAPI document)."""
    model_config = ConfigDict(extra="allow")
    type: str
    title: str
    status: int
    detail: str
    field: Optional[str] = None
    limit: Optional[str] = None
    value: Optional[float] = None


class Problem(Exception):
    def __init__(self, status: int, slug: str, title: str, detail: str, *,
                 headers: Optional[dict[str, str]] = None, **extra: Any):
        super().__init__(detail)
        self.status, self.slug, self.title, self.detail = status, slug, title, detail
        self.headers = headers or {}
        self.extra = {k: v for k, v in extra.items() if v is not None}

    def body(self) -> dict:
        return {"type": TYPE_BASE + self.slug, "title": self.title, "status": self.status,
                "detail": self.detail, **self.extra}

    def response(self) -> JSONResponse:
        return JSONResponse(self.body(), status_code=self.status, headers=self.headers,
                            media_type=MEDIA_TYPE)

    def __reduce__(self):
        # raised in the body-parsing helper process and re-raised in the API process
        return (_restore, (self.status, self.slug, self.title, self.detail, self.headers,
                           self.extra))


def _restore(status, slug, title, detail, headers, extra) -> Problem:
    return Problem(status, slug, title, detail, headers=headers, **extra)


def bounded_field(path: Optional[str]) -> Optional[str]:
    """A field path for a client: at most FIELD_MAX_CHARS, its head and tail kept (a path into a
    deeply nested spec can be thousands of characters)."""
    if path is None or len(path) <= d.FIELD_MAX_CHARS:
        return path
    keep = (d.FIELD_MAX_CHARS - 1) // 2
    return path[:keep] + "…" + path[-keep:]


# --- the problems the API raises, one constructor each ------------------------------------------

def not_found(what: str = "job") -> Problem:
    return Problem(404, "not-found", "Not found", f"no such {what}")


def unauthorized(detail: str) -> Problem:
    return Problem(401, "unauthorized", "Unauthorized", detail,
                   headers={"WWW-Authenticate": 'Bearer realm="bccmesh"'})


def invalid(detail: str, field: Optional[str] = None, **extra: Any) -> Problem:
    return Problem(422, "invalid-input", "Invalid input", detail, field=bounded_field(field),
                   **extra)


def forbidden(detail: str) -> Problem:
    return Problem(403, "forbidden", "Forbidden", detail)


def storage_failed(err: OSError) -> Problem:
    """507 for a storage that cannot take the job's files (full, read-only, failing); the
    server's path stays out of the detail."""
    why = storage_trouble(err) or f"cannot be written ({err.strerror})"
    return Problem(507, "insufficient-storage", "Insufficient storage",
                   f"the job storage {why}; retry later",
                   headers={"Retry-After": str(d.RETRY_AFTER_UNAVAILABLE_S)})


def timed_out(detail: str) -> Problem:
    return Problem(408, "request-timeout", "Request timeout", detail,
                   headers={"Connection": "close"})


def too_large(limit: str, value: int, detail: str) -> Problem:
    return Problem(413, "limit-exceeded", "Limit exceeded", detail, limit=limit, value=value)


def too_many_jobs(value: int, retry_after: int = d.RETRY_AFTER_BUSY_S) -> Problem:
    return Problem(429, "too-many-jobs", "Too many active jobs",
                   f"MAX_ACTIVE_JOBS_PER_OWNER is {value}: wait until one of your queued or "
                   "running jobs finishes, or cancel one",
                   headers={"Retry-After": str(retry_after)}, limit="MAX_ACTIVE_JOBS_PER_OWNER",
                   value=value)


def conflict(detail: str, **extra: Any) -> Problem:
    return Problem(409, "conflict", "Conflict", detail, **extra)


def unavailable(detail: str) -> Problem:
    return Problem(503, "unavailable", "Service unavailable", detail,
                   headers={"Retry-After": str(d.RETRY_AFTER_UNAVAILABLE_S)})


def loc_path(loc: tuple | list) -> str:
    """('body', 'options', 'h_max') -> 'options.h_max'; list indices as [i]."""
    out = ""
    for part in loc:
        if part in ("body", "query", "path", "header") and not out:
            continue
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out


def validation_problem(errors: list[dict], prefix: str = "") -> Problem:
    """A pydantic/FastAPI error list -> 422 naming the first offending field (all in ``errors``)."""
    items = []
    for e in errors:
        path = loc_path(e.get("loc", ()))
        if prefix:
            path = prefix + ("." + path if path and not path.startswith("[") else path)
        msg = str(e.get("msg", "invalid"))
        if msg.startswith("Value error, "):
            msg = msg[len("Value error, "):]
        items.append({"field": bounded_field(path) or None, "message": msg})
    first = items[0] if items else {"field": None, "message": "invalid request"}
    detail = f"{first['field']}: {first['message']}" if first["field"] else first["message"]
    return invalid(detail, field=first["field"], errors=items)


def allowed_methods(request: Request) -> list[str]:
    """Every method some route serves on this path (Starlette's 405 names only the first route
    that matched the path, though GET and POST /v1/jobs are two routes)."""
    return [m for m in _METHODS
            if any(route.matches({**request.scope, "method": m})[0] == Match.FULL
                   for route in request.app.router.routes)]


_METHODS = ("GET", "HEAD", "POST", "PUT", "PATCH", "DELETE", "OPTIONS")


_STATUS_TITLES = {400: "Bad request", 401: "Unauthorized", 403: "Forbidden", 404: "Not found",
                  405: "Method not allowed", 406: "Not acceptable", 409: "Conflict",
                  408: "Request timeout", 411: "Length required", 413: "Content too large",
                  415: "Unsupported media type", 416: "Range not satisfiable",
                  422: "Invalid input", 429: "Too many requests", 431: "Header fields too large"}


def install(app: FastAPI) -> None:
    @app.exception_handler(Problem)
    async def _problem(request: Request, exc: Problem):
        return exc.response()

    @app.exception_handler(RequestValidationError)
    async def _validation(request: Request, exc: RequestValidationError):
        return validation_problem(list(exc.errors())).response()

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException):
        title = _STATUS_TITLES.get(exc.status_code, "Error")
        detail = exc.detail if isinstance(exc.detail, str) else title
        if exc.status_code == 404:
            detail = f"no such resource: {request.url.path}"
        headers = dict(exc.headers or {})
        if exc.status_code == 405:
            detail = f"{request.method} is not allowed on {request.url.path}"
            headers["Allow"] = ", ".join(allowed_methods(request))
        slug = title.lower().replace(" ", "-")
        return Problem(exc.status_code, slug, title, detail, headers=headers).response()

    @app.exception_handler(redis.exceptions.ConnectionError)
    @app.exception_handler(redis.exceptions.TimeoutError)
    async def _redis(request: Request, exc: Exception):
        log.warning("redis unreachable: %s", type(exc).__name__)
        return unavailable("the job queue (Redis) is unreachable; retry later").response()

    @app.exception_handler(Exception)
    async def _internal(request: Request, exc: Exception):
        log.exception("unexpected error on %s %s", request.method, request.url.path)
        return Problem(500, "internal", "Internal error",
                       "the server failed to handle the request; it has been logged").response()
