"""Liveness and readiness."""
from __future__ import annotations

import anyio
from fastapi import APIRouter, Request
from fastapi.responses import JSONResponse

from jobs import defaults as d
from .. import problems
from ..deps import RedisDep, StorageDep
from ..schemas import Health

router = APIRouter(tags=["health"])


@router.get("/healthz", operation_id="healthz", response_model=Health,
            summary="Liveness: the process answers")
async def healthz() -> dict:
    # on the event loop, not in the thread pool: it answers while every thread waits on Redis
    return {"status": "ok", "checks": {}}


@router.get("/readyz", operation_id="readyz", response_model=Health,
            summary="Readiness: Redis answers and the storage folder is writable",
            responses={503: {"description": "Redis or storage unusable: a problem with `checks`",
                             "content": {"application/problem+json": {
                                 "schema": {"$ref": "#/components/schemas/ProblemModel"}}}}})
async def readyz(r: RedisDep, storage: StorageDep):
    def _redis_ok() -> bool:
        try:
            return bool(r.ping())
        except Exception:
            return False
    checks = {"redis": await anyio.to_thread.run_sync(_redis_ok),
              "storage": await anyio.to_thread.run_sync(storage.usable)}
    if all(checks.values()):
        return JSONResponse({"status": "ok", "checks": checks})
    down = " and ".join(k for k, v in checks.items() if not v)
    return problems.Problem(503, "not-ready", "Not ready", f"{down} unusable",
                            headers={"Retry-After": str(d.RETRY_AFTER_UNAVAILABLE_S)},
                            checks=checks).response()
