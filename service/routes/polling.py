"""The two reads clients poll: a job's status (``GET /v1/jobs/{id}``) and a page of the caller's
jobs (``GET /v1/jobs``), one Redis round trip each (docs/design.md §4).

``job_status`` and ``job_page`` make the answers; the FastAPI routes of ``routes/jobs.py``
document the reads (OpenAPI) and call them, and so does :class:`PollingReads`, a pure ASGI
layer that serves these two reads before FastAPI's routing, dependencies and per-route
wrappers, which cost more CPU time than the rest of the read (bench/README.md, the service's
reads). What it does not take (another method or path, a query it does not parse as valid) goes
on to FastAPI, whose validation then answers; its errors go through the app's exception
handlers, so they are problem JSON as everywhere else.
"""
from __future__ import annotations

import inspect
import re
from typing import Optional

import anyio
import orjson
from fastapi.security.utils import get_authorization_scheme_param
from starlette.concurrency import run_in_threadpool
from starlette.requests import Request

from jobs import defaults as d
from jobs import records

from .. import jobs, problems
from ..deps import async_redis_of, owner_of_credentials

JSON_HEADERS = [(b"content-type", b"application/json")]
RETRY_AFTER = (b"retry-after", str(d.RETRY_AFTER_POLL_S).encode())
_LIST_PATH = "/v1/jobs"
_STATUS_PREFIX = "/v1/jobs/"
_ID_AT = len(_STATUS_PREFIX)
#: a query parameter's value as the fast path takes it (anything else goes to FastAPI)
_DIGITS = re.compile(r"[0-9]{1,10}")
_OFFSET_MAX = 2**31 - 1


async def job_status(state, owner: str, job_id: str) -> tuple[bytes, bool]:
    """The job's public JSON and whether it is active (queued or running: clients get a
    Retry-After); 404 problem for a job that does not exist or is another owner's."""
    rec = (await records.get_async(async_redis_of(state), job_id)
           if len(job_id) == 32 else None)
    if rec is None or rec.owner != owner:
        raise problems.not_found()
    if rec.status == records.SUCCEEDED:  # its statistics are read from the job's folder
        doc = await anyio.to_thread.run_sync(jobs.public, rec, state.storage)
    else:
        doc = jobs.public(rec, state.storage)
    return orjson.dumps(doc), rec.active


async def job_page(state, owner: str, limit: int, offset: int) -> bytes:
    """The owner's jobs, newest first (items without stats), as the list's JSON."""
    recs, total = await records.list_owner_async(async_redis_of(state), owner, offset, limit)
    nxt = f"/v1/jobs?limit={limit}&offset={offset + limit}" if offset + limit < total else None
    storage = state.storage
    return orjson.dumps({"items": [jobs.public(x, storage, with_stats=False) for x in recs],
                         "total": total, "limit": limit, "offset": offset, "next": nxt})


def _page_query(query: bytes) -> Optional[tuple[int, int]]:
    """(limit, offset) of a list query made only of valid ``limit`` and ``offset``; None for
    anything else (FastAPI parses and validates it: 422 naming the field)."""
    limit, offset = d.PAGE_LIMIT, 0
    if not query:
        return limit, offset
    for part in query.decode("latin-1").split("&"):
        name, eq, value = part.partition("=")
        if not eq or not _DIGITS.fullmatch(value):
            return None
        if name == "limit":
            limit = int(value)
        elif name == "offset":
            offset = int(value)
        else:
            return None
    if not (1 <= limit <= d.PAGE_LIMIT_MAX and 0 <= offset <= _OFFSET_MAX):
        return None
    return limit, offset


def _authorization(scope) -> str:
    for name, value in scope["headers"]:
        if name == b"authorization":
            return value.decode("latin-1")
    return ""


class PollingReads:
    """Pure ASGI middleware: ``GET /v1/jobs/{id}`` and ``GET /v1/jobs`` answered here.

    ``api`` is the FastAPI app (its state and exception handlers); ``routes`` the jobs
    router's routes, so that ``scope["route"]`` names the route template as FastAPI's routing
    would (the request metrics count by it)."""

    def __init__(self, app, api, routes):
        self.app = app
        self.api = api
        by_name = {getattr(r, "name", None): r for r in routes}
        self.status_route = by_name["get_job"]
        self.list_route = by_name["list_jobs"]

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http" or scope["method"] != "GET":
            return await self.app(scope, receive, send)
        path = scope["path"]
        job_id = page = None
        if path == _LIST_PATH:
            page = _page_query(scope["query_string"])
            if page is None:
                return await self.app(scope, receive, send)
            scope["route"] = self.list_route
        elif path.startswith(_STATUS_PREFIX) and len(path) > _ID_AT and "/" not in path[_ID_AT:]:
            job_id = path[_ID_AT:]
            scope["route"] = self.status_route
        else:
            return await self.app(scope, receive, send)
        state = self.api.state
        try:
            scheme, key = get_authorization_scheme_param(_authorization(scope))
            owner = owner_of_credentials(state.keyring, scheme, key)
            if job_id is not None:
                body, retry = await job_status(state, owner, job_id)
            else:
                body, retry = await job_page(state, owner, *page), False
        except Exception as exc:
            handler = self._handler_for(exc)
            if handler is None:
                raise
            request = Request(scope, receive)
            response = (await handler(request, exc) if inspect.iscoroutinefunction(handler)
                        else await run_in_threadpool(handler, request, exc))
            return await response(scope, receive, send)
        headers = [(b"content-length", str(len(body)).encode()), *JSON_HEADERS]
        if retry:
            headers.append(RETRY_AFTER)
        await send({"type": "http.response.start", "status": 200, "headers": headers})
        await send({"type": "http.response.body", "body": body})

    def _handler_for(self, exc: Exception):
        handlers = self.api.exception_handlers
        for cls in type(exc).__mro__:
            if cls in handlers:
                return handlers[cls]
        return None
