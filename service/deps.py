"""Request dependencies as ``Annotated`` aliases (the full-stack-fastapi-template habit)."""
from __future__ import annotations

import asyncio
from typing import Annotated, Optional

import redis
import redis.asyncio
from fastapi import Depends, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from jobs import queue as rq_queue

from jobs import defaults as d
from . import problems
from .auth import KeyRing
from jobs.settings import Settings
from jobs.storage import Storage

_bearer = HTTPBearer(auto_error=False, description="API key: `Authorization: Bearer KEY`")


# The dependencies are coroutines: FastAPI runs a plain function in its thread pool, a hop per
# dependency and request; these only read app.state (and the keys file's stat).

async def get_settings(request: Request) -> Settings:
    return request.app.state.settings


async def get_redis(request: Request) -> redis.Redis:
    return request.app.state.redis


async def get_async_redis(request: Request) -> redis.asyncio.Redis:
    return async_redis_of(request.app.state)


def async_redis_of(state) -> redis.asyncio.Redis:
    """The API's ``redis.asyncio`` client (of ``app.state``) for reads on the event loop, made
    on first use in the loop that serves the requests (a new loop, e.g. a second test client,
    gets its own)."""
    loop = asyncio.get_running_loop()
    held = getattr(state, "async_redis", None)
    if held is None or held[0] is not loop:  # its connections belong to one loop
        if not state.settings.redis_url:
            raise problems.unavailable("the job queue (Redis) is not configured")
        held = state.async_redis = (loop, rq_queue.connect_async(state.settings.redis_url))
    return held[1]


async def get_storage(request: Request) -> Storage:
    return request.app.state.storage


async def current_owner(request: Request,
                  cred: Annotated[Optional[HTTPAuthorizationCredentials], Depends(_bearer)]) -> str:
    return owner_of_credentials(request.app.state.keyring, cred.scheme if cred else "",
                                cred.credentials if cred else "")


def owner_of_credentials(ring: KeyRing, scheme: str, key: str) -> str:
    """The owner of an ``Authorization: <scheme> <key>`` header (``fastapi.security``'s split
    of it); 401 problem without a bearer key or with one not in the keys file."""
    if ring.open:
        return d.LOCAL_OWNER
    if scheme.lower() != "bearer" or not key:
        raise problems.unauthorized("an API key is required: Authorization: Bearer KEY")
    try:
        owner = ring.owner_of(key)
    except (OSError, ValueError):
        raise problems.unavailable("the API keys file cannot be read") from None
    if owner is None:
        raise problems.unauthorized("the API key is not valid")
    return owner


async def require_admin(request: Request,
                        cred: Annotated[Optional[HTTPAuthorizationCredentials],
                                        Depends(_bearer)]) -> None:
    """Numbers about every owner (/metrics) are for the owners in BCCMESH_ADMIN_OWNERS; in open
    mode (no keys file) for everyone, like the API."""
    if request.app.state.keyring.open:
        return
    owner = await current_owner(request, cred)
    if owner not in request.app.state.settings.admins:
        raise problems.forbidden("only the owners named in BCCMESH_ADMIN_OWNERS may read this")


SettingsDep = Annotated[Settings, Depends(get_settings)]
RedisDep = Annotated[redis.Redis, Depends(get_redis)]
StorageDep = Annotated[Storage, Depends(get_storage)]
CurrentOwner = Annotated[str, Depends(current_owner)]
BearerCredentials = Annotated[Optional[HTTPAuthorizationCredentials], Depends(_bearer)]
