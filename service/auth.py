"""Owners and API keys.

The keys file (``BCCMESH_API_KEYS_FILE``) holds lines ``owner:sha256hex`` (the SHA-256 of the
key, never the key); ``#`` starts a comment. A request carries ``Authorization: Bearer KEY``; the
key's hash is compared with every entry in constant time. Without a keys file the service is
open for one local owner (and ``bccmesh serve`` binds 127.0.0.1).
"""
from __future__ import annotations

import hashlib
import hmac
import os
import re
import secrets
from pathlib import Path
from typing import Optional

OWNER = re.compile(r"^[A-Za-z0-9_.@-]{1,64}$")
HEX = re.compile(r"^[0-9a-f]{64}$")


def hash_key(key: str) -> str:
    return hashlib.sha256(key.encode()).hexdigest()


def new_key() -> str:
    return "bcc_" + secrets.token_urlsafe(32)


def parse_keys(text: str, source: str = "keys file") -> list[tuple[str, str]]:
    out = []
    for n, line in enumerate(text.splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        owner, sep, digest = line.rpartition(":")
        digest = digest.strip().lower()
        if not sep or not OWNER.match(owner) or not HEX.match(digest):
            raise ValueError(f"{source} line {n}: expected owner:sha256hex")
        out.append((owner, digest))
    return out


class KeyRing:
    """The keys file, re-read when it changes (keys can be added while the service runs)."""

    def __init__(self, path: Optional[Path]):
        self.path = Path(path) if path else None
        self._stamp: Optional[tuple] = None
        self._entries: list[tuple[str, str]] = []

    @property
    def open(self) -> bool:
        return self.path is None

    def _load(self) -> list[tuple[str, str]]:
        st = os.stat(self.path)
        stamp = (st.st_mtime_ns, st.st_size, st.st_ino)
        if stamp != self._stamp:
            self._entries = parse_keys(self.path.read_text(), "API keys file")
            self._stamp = stamp
        return self._entries

    def owner_of(self, key: str) -> Optional[str]:
        digest = hash_key(key)
        found = None
        for owner, h in self._load():
            # compare every entry, so the time does not tell where (or whether) a key matched
            if hmac.compare_digest(digest, h) and found is None:
                found = owner
        return found


def add_key(path: Path, owner: str) -> str:
    """Appends ``owner:sha256(key)`` to the keys file (created 0600) and returns the new key."""
    if not OWNER.match(owner):
        raise ValueError("owner: letters, digits and _ . @ - only, at most 64")
    key = new_key()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o600)
    with os.fdopen(fd, "a") as f:
        f.write(f"{owner}:{hash_key(key)}\n")
    return key
