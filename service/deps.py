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


SettingsDep = Annotated[Settings, Depends(get_settings)]
RedisDep = Annotated[redis.Redis, Depends(get_redis)]
StorageDep = Annotated[Storage, Depends(get_storage)]
CurrentOwner = Annotated[str, Depends(current_owner)]
