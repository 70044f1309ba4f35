"""Connection limits that uvicorn lacks: a deadline for a request's head, a bound on its
bytes, a cap on open connections and on requests per keep-alive connection.

uvicorn (0.58, httptools) arms no timer before a connection's first request head, and a
byte of a later head cancels its keep-alive timer, so a client that sends a head one byte
at a time, or never finishes it, holds its socket for ever: 1,100 such connections took
every file descriptor of a test server and failed every route. llhttp also bounds neither
the head's size nor the number of connections. ``GuardedProtocol`` adds, per connection:

* ``header_timeout_s``: the whole head must arrive within this time of its first byte (of
  the connection's opening for the first request): else 408 problem+json, closed;
* ``max_head_bytes``: a head larger than this (counted in the reads that carry it) gets
  431, closed;
* ``max_connections``: a connection accepted while that many are open takes the place of
  the one that has waited longest (at least EVICT_AFTER_S) for its next request head, or
  for the rest of it: that one gets 408 and is closed, so a flood of unfinished heads
  cannot shut out a client that sends a whole request. With none such (every connection
  busy: SSE streams, long-polls, running requests) the new one is answered 503
  problem+json with Retry-After as soon as it sends (or after REFUSAL_WAIT_S) and closed,
  holding its socket no longer; past OVERFLOW_SHARE more it is closed unanswered;
* ``max_requests``: the response to a connection's max_requests-th request closes it
  (nginx's keepalive_requests), so one client cannot keep one connection for ever.

The time a kept-alive connection may stay idle between requests is uvicorn's own
``timeout_keep_alive``. The body's pace is bounded by service.http.limits (408).
"""

from __future__ import annotations

import asyncio
import http
import json
import logging
import time
from dataclasses import dataclass
from typing import ClassVar

from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol

from embank.service.errors import PROBLEM_BASE

log = logging.getLogger("embank.service.http.connections")

REFUSAL_WAIT_S = 1.0  # how long a refused connection may take to send its request
EVICT_AFTER_S = 1.0  # a connection waiting for a head this long may give its place up
OVERFLOW_SHARE = 0.25  # refused connections answered beyond max_connections, as a share of it
RETRY_AFTER_S = 1  # whole seconds, as Retry-After takes them
LOG_EVERY_S = 10.0  # refusals are logged once per this many seconds, not once each


@dataclass(frozen=True)
class ConnectionLimits:
    """The limits of ``GuardedProtocol`` (module docstring)."""

    header_timeout_s: float
    max_head_bytes: int
    max_connections: int
    max_requests: int


def overflow_of(max_connections: int) -> int:
    """How many refused connections past max_connections are answered 503 at once."""
    return max(1, int(max_connections * OVERFLOW_SHARE))


def guarded_protocol(limits: ConnectionLimits) -> type[GuardedProtocol]:
    """A protocol class for uvicorn's ``Config(http=...)`` holding limits."""
    return type("GuardedProtocol", (GuardedProtocol,), {"limits": limits, "_waiting": {}})


class GuardedProtocol(HttpToolsProtocol):
    """uvicorn's httptools protocol with the limits of the module docstring."""

    limits: ClassVar[ConnectionLimits]
    # the server's connections waiting for a request head, since when, oldest first
    _waiting: ClassVar[dict[GuardedProtocol, float]]
    _last_log: ClassVar[float] = 0.0

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._head_timer: asyncio.TimerHandle | None = None
        self._in_head = False
        self._head_bytes = 0
        self._requests = 0
        self._refused = False

    # --- the connection ---------------------------------------------------------------
    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        already_open = len(self.connections)  # before this one joins them
        super().connection_made(transport)
        cap = self.limits.max_connections
        if already_open < cap or self._evict_longest_waiting():
            self._wait_for_head()
            self._arm_head_timer(self.limits.header_timeout_s)
            return
        self._note_refusal(already_open)
        if already_open >= cap + overflow_of(cap):
            transport.abort()  # far over the cap: no socket is held for an answer
            return
        self._refused = True
        self._arm_head_timer(REFUSAL_WAIT_S)

    def connection_lost(self, exc: Exception | None) -> None:
        self._cancel_head_timer()
        self._waiting.pop(self, None)
        super().connection_lost(exc)

    def data_received(self, data: bytes) -> None:
        if self._refused:  # its request is read (so the close is a FIN) and answered 503
            self._answer_and_close(*self._over_cap())
            return
        super().data_received(data)
        if self._in_head and not self.transport.is_closing():
            self._head_bytes += len(data)
            if self._head_bytes > self.limits.max_head_bytes:
                self._answer_and_close(
                    431,
                    "request-header-fields-too-large",
                    "Request head too large",
                    f"the request's head is larger than the limit of "
                    f"{self.limits.max_head_bytes} bytes (max_request_head_bytes)",
                )

    # --- httptools' callbacks ---------------------------------------------------------
    def on_message_begin(self) -> None:
        super().on_message_begin()
        self._in_head, self._head_bytes = True, 0
        if self._head_timer is None:  # a later request: its head has the time from now on
            self._arm_head_timer(self.limits.header_timeout_s)

    def on_headers_complete(self) -> None:
        self._in_head = False
        self._cancel_head_timer()
        self._waiting.pop(self, None)
        self._requests += 1
        super().on_headers_complete()
        if self._requests >= self.limits.max_requests and self.cycle is not None:
            self.cycle.keep_alive = False  # this response closes the connection

    def on_response_complete(self) -> None:
        super().on_response_complete()
        if not self.transport.is_closing() and (self.cycle is None or self.cycle.response_complete):
            self._wait_for_head()  # idle until its next request (none pipelined)

    # --- the connections waiting for a head ------------------------------------------
    def _wait_for_head(self) -> None:
        self._waiting.pop(self, None)
        self._waiting[self] = time.monotonic()

    def _evict_longest_waiting(self) -> bool:
        """Close the connection that has waited longest for a head, if for EVICT_AFTER_S
        (408); whether one was closed."""
        if not self._waiting:
            return False
        oldest, since = next(iter(self._waiting.items()))
        waited_s = time.monotonic() - since
        if waited_s < EVICT_AFTER_S:
            return False
        del self._waiting[oldest]
        oldest._answer_and_close(
            408,
            "request-timeout",
            "Request head too slow",
            f"no whole request head came in {waited_s:.1f} s while the service held its limit "
            f"of {self.limits.max_connections} open connections (max_connections)",
        )
        return True

    # --- timers and answers -----------------------------------------------------------
    def _arm_head_timer(self, delay_s: float) -> None:
        self._cancel_head_timer()
        self._head_timer = self.loop.call_later(delay_s, self._head_timed_out)

    def _cancel_head_timer(self) -> None:
        if self._head_timer is not None:
            self._head_timer.cancel()
            self._head_timer = None

    def _head_timed_out(self) -> None:
        self._head_timer = None
        if self._refused:
            self._answer_and_close(*self._over_cap())
            return
        self._answer_and_close(
            408,
            "request-timeout",
            "Request head too slow",
            f"the request's head did not arrive within {self.limits.header_timeout_s:g} s "
            "(header_timeout_s)",
        )

    def _over_cap(self) -> tuple[int, str, str, str, dict[str, str]]:
        return (
            503,
            "too-many-connections",
            "Too many connections",
            f"the service holds its limit of {self.limits.max_connections} open connections "
            "(max_connections); retry later",
            {"Retry-After": str(RETRY_AFTER_S)},
        )

    def _answer_and_close(
        self,
        status: int,
        slug: str,
        title: str,
        detail: str,
        headers: dict[str, str] | None = None,
    ) -> None:
        """Send a problem+json and close, unless a response is under way on the connection
        (a pipelined head behind it): then the connection is only closed."""
        if self.transport.is_closing():
            return
        self._cancel_head_timer()
        if self.cycle is None or self.cycle.response_complete:
            self.transport.write(problem_response(status, slug, title, detail, headers or {}))
        self.transport.close()

    @classmethod
    def _note_refusal(cls, already_open: int) -> None:
        now = time.monotonic()
        if now - cls._last_log >= LOG_EVERY_S:
            cls._last_log = now
            log.warning(
                "refusing connections: %d open, the limit is %d (max_connections)",
                already_open,
                cls.limits.max_connections,
            )


def problem_response(
    status: int, slug: str, title: str, detail: str, headers: dict[str, str]
) -> bytes:
    """The bytes of a whole HTTP/1.1 problem+json response that closes its connection."""
    body = json.dumps(
        {"type": PROBLEM_BASE + slug, "title": title, "status": status, "detail": detail}
    ).encode()
    lines = [
        f"HTTP/1.1 {status} {http.HTTPStatus(status).phrase}",
        "content-type: application/problem+json",
        f"content-length: {len(body)}",
        "connection: close",
        *(f"{name}: {value}" for name, value in headers.items()),
    ]
    return ("\r\n".join(lines) + "\r\n\r\n").encode() + body
