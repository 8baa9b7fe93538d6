"""Request dependencies as ``Annotated`` aliases (the full-stack-fastapi-template habit)."""
from __future__ import annotations

from typing import Annotated, Optional

import redis
from fastapi import Depends, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from . import defaults as d
from . import problems
from .auth import KeyRing
from .settings import Settings
from .storage import Storage

_bearer = HTTPBearer(auto_error=False, description="API key: `Authorization: Bearer KEY`")


def get_settings(request: Request) -> Settings:
    return request.app.state.settings


def get_redis(request: Request) -> redis.Redis:
    return request.app.state.redis


def get_storage(request: Request) -> Storage:
    return request.app.state.storage


def current_owner(request: Request,
                  cred: Annotated[Optional[HTTPAuthorizationCredentials], Depends(_bearer)]) -> str:
    ring: KeyRing = request.app.state.keyring
    if ring.open:
        return d.LOCAL_OWNER
    if cred is None or cred.scheme.lower() != "bearer" or not cred.credentials:
        raise problems.unauthorized("an API key is required: Authorization: Bearer KEY")
    try:
        owner = ring.owner_of(cred.credentials)
    except (OSError, ValueError):
        raise problems.unavailable("the API keys file cannot be read") from None
    if owner is None:
        raise problems.unauthorized("the API key is not valid")
    return owner


def require_admin(request: Request,
                  cred: Annotated[Optional[HTTPAuthorizationCredentials], Depends(_bearer)]) -> None:
    """Numbers about every owner (/metrics) are for the owners in BCCMESH_ADMIN_OWNERS; in open
    mode (no keys file) for everyone, like the API."""
    if request.app.state.keyring.open:
        return
    owner = current_owner(request, cred)
    if owner not in request.app.state.settings.admins:
        raise problems.forbidden("only the owners named in BCCMESH_ADMIN_OWNERS may read this")


SettingsDep = Annotated[Settings, Depends(get_settings)]
RedisDep = Annotated[redis.Redis, Depends(get_redis)]
StorageDep = Annotated[Storage, Depends(get_storage)]
CurrentOwner = Annotated[str, Depends(current_owner)]
