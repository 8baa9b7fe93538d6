"""The HTTP/1.1 connection of `bccmesh serve` (uvicorn's httptools protocol, bounded):

* a client has ``header_timeout_s`` to send a request line and its headers, on a new connection
  and on a kept-alive one once a byte of the next head has come; then it gets a 408 problem and
  the connection is closed (uvicorn itself waits forever for a head that never ends, so held
  half-sent requests pile up). A head begun in the read that ended the request before it (a
  pipelining client) is closed by uvicorn's keep-alive timeout instead;
* a request head over ``max_head_bytes`` (uvicorn's h11 limit, 16 KiB, or its
  ``h11_max_incomplete_event_size`` setting) gets a 431 problem, whether it arrives whole or in
  pieces (httptools itself has no limit and buffers a head of any size), and a request the
  parser rejects a problem JSON body (400) instead of uvicorn's plain-text 400.

httptools rather than h11: a status read took 0.15–0.17 ms of the API's CPU with it against
0.24–0.25 ms with h11 in paired runs (bench/README.md, the service's reads). The body of a request is bounded by the app
(``service.jobs``: a pause longer than ``body_idle_timeout_s`` is a 408), so it holds whichever
server runs the app.
"""
from __future__ import annotations

import json

import httptools
from uvicorn.protocols.http.h11_impl import DEFAULT_MAX_INCOMPLETE_EVENT_SIZE
from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol

from . import problems

_REASONS = {400: b"Bad Request", 408: b"Request Timeout", 431: b"Request Header Fields Too Large"}


def _problem_bytes(status: int, title: str, detail: str) -> bytes:
    body = json.dumps(problems.Problem(status, title.lower().replace(" ", "-"), title,
                                       detail).body()).encode()
    head = (b"HTTP/1.1 %d %s\r\ncontent-type: %s\r\ncontent-length: %d\r\n"
            b"connection: close\r\n\r\n" % (status, _REASONS[status],
                                             problems.MEDIA_TYPE.encode(), len(body)))
    return head + body


class _OneWritePerStep:
    """The connection's transport, with the writes of one event-loop step sent in one.

    uvicorn writes a response's head when the app starts it and the body when the app sends it;
    uvloop sends each write at once, so a small response cost two send() calls and two packets
    for the client to wake up for. Held writes go out at the end of the step (``call_soon``), or
    at once past ``FLUSH_BYTES``; every other use of the transport passes through."""

    FLUSH_BYTES = 1 << 16

    def __init__(self, transport, loop):
        self._transport = transport
        self._loop = loop
        self._held: list[bytes] | None = None
        self._held_bytes = 0

    def write(self, data: bytes) -> None:
        if self._held is None:
            self._held, self._held_bytes = [data], len(data)
            self._loop.call_soon(self._flush)
        else:
            self._held.append(data)
            self._held_bytes += len(data)
        if self._held_bytes > self.FLUSH_BYTES:
            self._flush()

    def writelines(self, lines) -> None:
        for data in lines:
            self.write(data)

    def _flush(self) -> None:
        held, self._held = self._held, None
        if held and not self._transport.is_closing():
            self._transport.write(held[0] if len(held) == 1 else b"".join(held))

    def close(self) -> None:
        self._flush()
        self._transport.close()

    def write_eof(self) -> None:
        self._flush()
        self._transport.write_eof()

    def abort(self) -> None:
        self._held = None
        self._transport.abort()

    def __getattr__(self, name):
        return getattr(self._transport, name)


class _HeadTooLarge(Exception):
    """Raised from the parser's callback; httptools hands it back as HttpParserCallbackError."""


class BoundedHttpToolsProtocol(HttpToolsProtocol):
    header_timeout_s: float = 10.0

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.max_head_bytes = (self.config.h11_max_incomplete_event_size
                               or DEFAULT_MAX_INCOMPLETE_EVENT_SIZE)
        self._head_timer = None
        # True from the end of a request (or the connection's start) to the end of the next
        # request's head; _head_bytes counts the bytes read meanwhile, from the read after the
        # one where the last request ended (so it never counts a body, and bounds a head that
        # never ends within the limit and one read)
        self._head_open = True
        self._head_bytes = 0

    # --- the head timer and size ---

    def connection_made(self, transport) -> None:
        super().connection_made(_OneWritePerStep(transport, self.loop))
        self._head_timer = self.loop.call_later(self.header_timeout_s, self._head_late)

    def connection_lost(self, exc) -> None:
        self._stop_head_timer()
        super().connection_lost(exc)

    def data_received(self, data: bytes) -> None:
        self._unset_keepalive_if_required()
        if self._head_open:
            self._head_bytes += len(data)
        try:
            self.parser.feed_data(data)
        except httptools.HttpParserUpgrade:
            if self._should_upgrade():
                self.handle_websocket_upgrade()
            else:
                self._unsupported_upgrade_warning()
            return
        except httptools.HttpParserError as e:
            if isinstance(e.__context__, _HeadTooLarge) or isinstance(e, _HeadTooLarge):
                self._refuse_large_head()
            else:
                self._refuse_unparseable(e)
            return
        if self._head_open and self._head_bytes:  # part of a head came: its clock runs
            if self._head_bytes > self.max_head_bytes:  # still incomplete, and too large
                self._refuse_large_head()
            elif self._head_timer is None:
                self._head_timer = self.loop.call_later(self.header_timeout_s, self._head_late)
        elif self._head_timer is not None:
            # a head ended (and maybe its request too: an idle kept-alive connection is
            # uvicorn's keep-alive timer's)
            self._stop_head_timer()

    def on_headers_complete(self) -> None:
        self._head_open = False
        # the head whole, measured by its parts (a few microseconds; the line's and each
        # header's separators counted as 4 bytes)
        if len(self.url) + sum(len(n) + len(v) + 4 for n, v in self.headers) > self.max_head_bytes:
            raise _HeadTooLarge()
        super().on_headers_complete()

    def on_message_complete(self) -> None:
        self._head_open = True
        self._head_bytes = 0
        super().on_message_complete()

    def _refuse_large_head(self) -> None:
        self._refuse(431, "Header fields too large",
                     "the request line and headers exceed the server's limit")

    def _refuse(self, status: int, title: str, detail: str) -> None:
        self._stop_head_timer()
        if not self.transport.is_closing():
            self.transport.write(_problem_bytes(status, title, detail))
            self.transport.close()

    def _stop_head_timer(self) -> None:
        if self._head_timer is not None:
            self._head_timer.cancel()
            self._head_timer = None

    def _head_late(self) -> None:
        self._head_timer = None
        if not self._head_open or self.transport.is_closing():
            return
        if self.cycle is not None and not self.cycle.response_complete:
            # the bytes are a pipelined request's, behind a response still being sent: the
            # head's clock starts again once it is that request's turn
            self._head_timer = self.loop.call_later(self.header_timeout_s, self._head_late)
            return
        self._refuse(408, "Request timeout",
                     f"the request line and headers did not arrive within {self.header_timeout_s:g} s")

    # --- unparseable requests ---

    def _refuse_unparseable(self, err: Exception) -> None:
        why = f": {err}" if str(err) else ""
        self._refuse(400, "Bad request", f"not a valid HTTP/1.1 request{why}")

    def send_400_response(self, msg: str) -> None:
        self._refuse(400, "Bad request", f"not a valid HTTP/1.1 request: {msg}")


class SettingsBoundedProtocol(BoundedHttpToolsProtocol):
    """The bounded protocol with the head timeout of the environment's settings, by import
    path: the API processes of ``bccmesh serve --api-workers N`` are spawned and load it."""

    @property
    def header_timeout_s(self) -> float:  # type: ignore[override]
        from jobs.settings import get_settings
        return get_settings().header_timeout_s


def protocol_class(header_timeout_s: float) -> type[BoundedHttpToolsProtocol]:
    """uvicorn's ``http=`` argument: the bounded protocol with this head timeout."""
    return type("BoundedHttpToolsProtocol", (BoundedHttpToolsProtocol,),
                {"header_timeout_s": header_timeout_s})
