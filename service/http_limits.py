"""The HTTP/1.1 connection of `bccmesh serve` (uvicorn's h11 protocol, bounded):

* a client has ``header_timeout_s`` to send a request line and its headers, on a new connection
  and on a kept-alive one; then it gets a 408 problem and the connection is closed (uvicorn
  itself waits forever for a head that never ends, so held half-sent requests pile up);
* a request h11 cannot parse gets a problem JSON body (400) instead of uvicorn's plain-text
  400, and a head over uvicorn's h11 size limit (16 KiB) a 431 problem; h11 checks that limit
  only on a head still incomplete, so a head that arrives whole in one read is measured here.

The body of a request is bounded by the app (``service.jobs``: a pause longer than
``body_idle_timeout_s`` is a 408), so it holds whichever server runs the app.
"""
from __future__ import annotations

import json
from typing import Optional

import h11
from uvicorn.protocols.http.h11_impl import DEFAULT_MAX_INCOMPLETE_EVENT_SIZE, H11Protocol

from . import problems

_REASONS = {400: b"Bad Request", 408: b"Request Timeout", 431: b"Request Header Fields Too Large"}


def _problem_bytes(status: int, title: str, detail: str) -> bytes:
    body = json.dumps(problems.Problem(status, title.lower().replace(" ", "-"), title,
                                       detail).body()).encode()
    head = (b"HTTP/1.1 %d %s\r\ncontent-type: %s\r\ncontent-length: %d\r\n"
            b"connection: close\r\n\r\n" % (status, _REASONS[status],
                                             problems.MEDIA_TYPE.encode(), len(body)))
    return head + body


class BoundedH11Protocol(H11Protocol):
    header_timeout_s: float = 10.0

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._head_timer = None
        self._protocol_error: Optional[h11.RemoteProtocolError] = None
        next_event = self.conn.next_event

        def remembering_next_event():
            try:
                return next_event()
            except h11.RemoteProtocolError as e:  # uvicorn drops it; its status hint tells 431
                self._protocol_error = e
                raise
        self.conn.next_event = remembering_next_event

    # --- the head timer ---

    def connection_made(self, transport) -> None:
        super().connection_made(transport)
        self._watch_head()

    def data_received(self, data: bytes) -> None:
        if self.conn.their_state is h11.IDLE and self._head_too_large(data):
            self._refuse_large_head()
            return
        super().data_received(data)
        self._watch_head()

    def _head_too_large(self, data: bytes) -> bool:
        limit = self.config.h11_max_incomplete_event_size or DEFAULT_MAX_INCOMPLETE_EVENT_SIZE
        pending = self.conn.trailing_data[0]
        if len(pending) + len(data) <= limit:
            return False
        end = (pending + data).find(b"\r\n\r\n")
        return end == -1 or end > limit

    def _refuse_large_head(self) -> None:
        self._stop_head_timer()
        self.transport.write(_problem_bytes(
            431, "Header fields too large",
            "the request line and headers exceed the server's limit"))
        self.transport.close()

    def connection_lost(self, exc) -> None:
        self._stop_head_timer()
        super().connection_lost(exc)

    def _watch_head(self) -> None:
        """Armed while a request head is awaited with bytes of it received (or on a fresh
        connection); stopped once a request is under way. Idle kept-alive connections are
        uvicorn's keep-alive timer's."""
        waiting = self.conn.their_state is h11.IDLE and not self.transport.is_closing()
        fresh = self.cycle is None
        if waiting and (fresh or self.conn.trailing_data[0]):
            if self._head_timer is None:
                self._head_timer = self.loop.call_later(self.header_timeout_s, self._head_late)
        else:
            self._stop_head_timer()

    def _stop_head_timer(self) -> None:
        if self._head_timer is not None:
            self._head_timer.cancel()
            self._head_timer = None

    def _head_late(self) -> None:
        self._head_timer = None
        if self.conn.their_state is h11.IDLE and not self.transport.is_closing():
            self.transport.write(_problem_bytes(
                408, "Request timeout",
                f"the request line and headers did not arrive within {self.header_timeout_s:g} s"))
            self.transport.close()

    # --- unparseable requests ---

    def send_400_response(self, msg: str) -> None:
        err, self._protocol_error = self._protocol_error, None
        if err is not None and getattr(err, "error_status_hint", 400) == 431:
            self._refuse_large_head()
            return
        why = f": {err}" if err is not None and str(err) else ""
        self._stop_head_timer()
        self.transport.write(_problem_bytes(400, "Bad request",
                                            f"not a valid HTTP/1.1 request{why}"))
        self.transport.close()


class SettingsBoundedH11Protocol(BoundedH11Protocol):
    """The bounded protocol with the head timeout of the environment's settings, by import
    path: the API processes of ``bccmesh serve --api-workers N`` are spawned and load it."""

    @property
    def header_timeout_s(self) -> float:  # type: ignore[override]
        from jobs.settings import get_settings
        return get_settings().header_timeout_s


def protocol_class(header_timeout_s: float) -> type[BoundedH11Protocol]:
    """uvicorn's ``http=`` argument: the bounded protocol with this head timeout."""
    return type("BoundedH11Protocol", (BoundedH11Protocol,), {"header_timeout_s": header_timeout_s})
