"""Limits in front of every route and for every upload (docs/service.md, "Limits").

* ``BodySizeLimitMiddleware`` (pure ASGI): a declared body over ``max_upload_bytes`` gets 413
  at once; a ``Content-Encoding`` other than identity gets 415 (bodies are never inflated,
  so a gzip bomb is never decoded); a body whose next bytes do not arrive within
  ``body_read_timeout_s`` ends the request with 408 and the connection is closed.
  Survey uploads also count the bytes as they stream in (routes/surveys.py), which covers
  bodies sent without a Content-Length.
* ``upload_limits(settings, role)``: the terrain readers' limits (cells, points, header
  bytes) for a role; ``Deadline``: decoding and gridding stop at ``decode_timeout_s`` or when
  the server begins to shut down.
"""

from __future__ import annotations

import asyncio
import json
import time
from collections.abc import Callable

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from embank.service.errors import (
    PROBLEM_BASE,
    MapRejected,
    NotReady,
    PayloadTooLarge,
    RequestTimeout,
)
from embank.service.settings import Settings
from embank.terrain.io.limits import ReadLimits


class BodySizeLimitMiddleware:
    """Pure ASGI: refuse a request whose Content-Length exceeds max_bytes or whose body is
    encoded (RFC 9457 problems), and time out a body that stalls."""

    def __init__(
        self,
        app: ASGIApp,
        max_bytes: int,
        body_timeout_s: float | None = None,
        max_json_bytes: int | None = None,
    ):
        self.app = app
        self.max_bytes = max_bytes
        self.body_timeout_s = body_timeout_s
        self.max_json_bytes = max_json_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "http":
            path = scope.get("path", "")
            length = _header(scope, b"content-length")
            declared = int(length) if length and length.isdigit() else None
            limit, what = self._limit(scope)
            if declared is not None and declared > limit:
                detail = f"the request body of {declared:,} bytes exceeds the limit of {limit:,} bytes{what}"
                await _problem(
                    send, 413, "payload-too-large", "Upload over the size limit", detail, path
                )
                return
            encoding = (_header(scope, b"content-encoding") or "identity").strip().lower()
            if encoding != "identity":
                detail = (
                    f"Content-Encoding {encoding[:40]!r} is not supported: send the body "
                    "uncompressed (uploads are compressed formats already: LAZ, deflate GeoTIFF)"
                )
                await _problem(
                    send, 415, "unsupported-media-type", "Unsupported upload format", detail, path
                )
                return
            receive = _guarded_receive(receive, self.body_timeout_s, limit, what)
        await self.app(scope, receive, send)

    def _limit(self, scope: Scope) -> tuple[int, str]:
        """JSON documents the routes parse (designs, sites, tokens) get max_json_bytes; survey
        uploads (map JSON too) stream through routes/surveys.py under max_bytes."""
        media = (_header(scope, b"content-type") or "").split(";")[0].strip().lower()
        is_upload = scope.get("path", "").endswith("/surveys")
        json_limit = self.max_json_bytes or self.max_bytes
        if json_limit < self.max_bytes and media.endswith("json") and not is_upload:
            return json_limit, " for a JSON document (max_json_bytes)"
        return self.max_bytes, ""


def _guarded_receive(receive: Receive, timeout_s: float | None, limit: int, what: str) -> Receive:
    """receive() that, while the body is incomplete, raises RequestTimeout when it stalls
    for timeout_s and PayloadTooLarge when more than limit bytes arrive (chunked bodies)."""
    done = False
    size = 0

    async def guarded() -> Message:
        nonlocal done, size
        if done:
            return await receive()  # after the body: disconnect waits (SSE) are not timed
        try:
            message = await asyncio.wait_for(receive(), timeout_s)
        except TimeoutError:
            raise RequestTimeout(
                f"no bytes of the request body arrived for {timeout_s:g} s "
                "(body_read_timeout_s); the connection is closed"
            ) from None
        if message.get("type") != "http.request" or not message.get("more_body", False):
            done = True
        size += len(message.get("body", b""))
        if size > limit:
            raise PayloadTooLarge(
                f"the request body exceeds the limit of {limit:,} bytes{what}",
                headers={"Connection": "close"},
            )
        return message

    return guarded


def _header(scope: Scope, name: bytes) -> str | None:
    for key, value in scope.get("headers", ()):
        if key == name:
            return value.decode("latin-1")
    return None


async def _problem(send: Send, status: int, slug: str, title: str, detail: str, path: str) -> None:
    body = json.dumps(
        {
            "type": PROBLEM_BASE + slug,
            "title": title,
            "status": status,
            "detail": detail,
            "instance": path,
        }
    ).encode()
    headers = [
        (b"content-type", b"application/problem+json"),
        (b"content-length", str(len(body)).encode()),
        (b"connection", b"close"),
    ]
    await send({"type": "http.response.start", "status": status, "headers": headers})
    await send({"type": "http.response.body", "body": body})


def upload_limits(settings: Settings, role: str) -> ReadLimits:
    """The readers' limits for an upload by role: role_max_* override max_cells/max_points."""
    return ReadLimits(
        max_cells=int(settings.role_max_cells.get(role, settings.max_cells)),
        max_points=int(settings.role_max_points.get(role, settings.max_points)),
        max_header_bytes=int(settings.max_header_bytes),
    )


class Deadline:
    """Checked between chunks of work: raises MapRejected past timeout_s, NotReady when
    stopping() says the server is shutting down."""

    def __init__(self, timeout_s: float, stopping: Callable[[], bool] = lambda: False):
        self.timeout_s = timeout_s
        self._end = time.monotonic() + timeout_s
        self._stopping = stopping

    def check(self, what: str) -> None:
        if self._stopping():
            raise NotReady(f"the service is shutting down; {what} was stopped, send it again")
        if time.monotonic() > self._end:
            raise MapRejected(
                f"{what} took longer than the limit of {self.timeout_s:g} s (decode_timeout_s)"
            )

