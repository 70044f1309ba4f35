"""Limits in front of every route and for every upload (docs/service.md, "Limits").

* ``BodySizeLimitMiddleware`` (pure ASGI): a declared body over its route's limit
  (``body_limit``: survey uploads ``max_upload_bytes``, Hops solves ``hops_max_bytes``, the
  Hops survey ``hops_survey_max_bytes``, any other route ``max_json_bytes``, whatever the
  Content-Type, or none) gets 413 at once; a
  ``Content-Encoding`` other than identity gets 415 (bodies are never inflated, so a gzip
  bomb is never decoded); a body whose next bytes do not arrive within
  ``body_read_timeout_s`` ends the request with 408 and the connection is closed; a body
  sent without a Content-Length is counted as it streams in, 413 past the limit. Hops
  solves every component by ``POST /solve`` with the component in the body's ``pointer``
  (which Hops writes before the inputs): a JSON /solve body has the survey's limit when
  the pointer in its first ``hops_token_window_bytes`` names the survey component (its
  head is read for it only when the body is over the solve's limit).
* ``upload_limits(settings, role)``: the terrain readers' limits (cells, points, header
  bytes) for a role; ``Deadline``: decoding and gridding stop at ``decode_timeout_s`` or when
  the server begins to shut down.
"""

from __future__ import annotations

import asyncio
import json
import re
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from embank.schemas.hops import pointer_path, reply
from embank.service.errors import (
    PROBLEM_BASE,
    MapRejected,
    NotReady,
    PayloadTooLarge,
    RequestTimeout,
    ServiceError,
)
from embank.service.settings import Settings
from embank.terrain.io.limits import ReadLimits

SURVEY_UPLOAD = re.compile(r"/v1/sites/[^/]+/surveys/?")
HOPS_SURVEY = "/hops/survey"  # the Hops component of big surveys (routes/hops.py)
POINTER = re.compile(rb'"pointer"\s*:\s*"([^"\\]{0,300})"')


@dataclass(frozen=True)
class BodyLimit:
    """The largest body a route takes, and the words a 413 names it with."""

    max_bytes: int
    what: str  # " for a survey upload (max_upload_bytes)"


def is_hops(path: str) -> bool:
    """Whether path is a Hops solve (routes/hops.py): /hops/<name> or /solve."""
    return path.rstrip("/") == "/solve" or path.startswith("/hops/")


def is_solve(path: str) -> bool:
    return path.rstrip("/") == "/solve"


def body_limit(settings: Settings, method: str, path: str, pointer: str | None = None) -> BodyLimit:
    """The body limit of a request by its route (a /solve: by its pointer); the media type
    never raises it (a route parses what it takes, and a body without a Content-Type is held
    to the same limit). max_upload_bytes caps every route's limit."""
    upload = BodyLimit(settings.max_upload_bytes, " for a survey upload (max_upload_bytes)")
    if method == "POST" and SURVEY_UPLOAD.fullmatch(path):
        return upload
    solves = pointer_path(pointer) if pointer and is_solve(path) else path.rstrip("/")
    if is_hops(path) and solves == HOPS_SURVEY:
        limit = BodyLimit(
            settings.hops_survey_max_bytes, " for a Hops survey (hops_survey_max_bytes)"
        )
    elif is_hops(path):
        limit = BodyLimit(settings.hops_max_bytes, " for a Hops solve (hops_max_bytes)")
    else:
        limit = BodyLimit(settings.max_json_bytes, " for a JSON document (max_json_bytes)")
    if limit.max_bytes > upload.max_bytes:
        return BodyLimit(upload.max_bytes, " for any body (max_upload_bytes)")
    return limit


class BodySizeLimitMiddleware:
    """Pure ASGI: refuse a request whose Content-Length exceeds its route's limit or whose
    body is encoded (RFC 9457 problems), and time out a body that stalls."""

    def __init__(self, app: ASGIApp, settings: Settings):
        self.app = app
        self.settings = settings

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "http":
            path = scope.get("path", "")
            length = header(scope, b"content-length")
            declared = int(length) if length and length.isdigit() else None
            limit = body_limit(self.settings, scope.get("method", ""), path)
            if is_solve(path) and self._may_be_survey(scope, declared):
                try:
                    receive, limit = await self._solve_limit(scope, receive)
                except ServiceError as exc:  # 408, 413 while the head was read
                    await send_problem(
                        send, exc.status, exc.slug, exc.title, exc.detail, path, exc.headers
                    )
                    return
            if declared is not None and declared > limit.max_bytes:
                detail = (
                    f"the request body of {declared:,} bytes exceeds the limit of "
                    f"{limit.max_bytes:,} bytes{limit.what}"
                )
                await send_problem(
                    send, 413, "payload-too-large", "Upload over the size limit", detail, path
                )
                return
            encoding = (header(scope, b"content-encoding") or "identity").strip().lower()
            if encoding != "identity":
                detail = (
                    f"Content-Encoding {encoding[:40]!r} is not supported: send the body "
                    "uncompressed (uploads are compressed formats already: LAZ, deflate GeoTIFF)"
                )
                await send_problem(
                    send, 415, "unsupported-media-type", "Unsupported upload format", detail, path
                )
                return
            receive = _guarded_receive(
                receive, self.settings.body_read_timeout_s, limit.max_bytes, limit.what
            )
        await self.app(scope, receive, send)

    def _may_be_survey(self, scope: Scope, declared: int | None) -> bool:
        """Whether a /solve body may take the survey's limit, a larger one: only a JSON body
        (Hops sends application/json) over the solve's limit has its head read for the
        pointer; any other gets the solve's 413 before a byte is read."""
        settings = self.settings
        media = (header(scope, b"content-type") or "").split(";")[0].strip().lower()
        larger = settings.hops_survey_max_bytes > settings.hops_max_bytes
        over = declared is None or declared > settings.hops_max_bytes
        return larger and over and media == "application/json"

    async def _solve_limit(self, scope: Scope, receive: Receive) -> tuple[Receive, BodyLimit]:
        """(the receive of the whole body, its limit) of a /solve whose head names its
        component in "pointer"; the head is read under the survey's limit and timeout."""
        settings = self.settings
        survey = body_limit(settings, "POST", HOPS_SURVEY)
        guarded = _guarded_receive(
            receive, settings.body_read_timeout_s, survey.max_bytes, survey.what
        )
        messages, head = await read_head(guarded, settings.hops_token_window_bytes)
        found = POINTER.search(head)
        pointer = found.group(1).decode("latin-1") if found else None
        limit = body_limit(settings, "POST", scope.get("path", ""), pointer)
        return replayed(messages, receive), limit  # counted again, head and all, by the caller


async def read_head(receive: Receive, window: int) -> tuple[list[Message], bytes]:
    """The body's messages until window bytes (or the whole body) came, and their bytes."""
    messages: list[Message] = []
    size = 0
    chunks = []
    while size < window:
        message = await receive()
        messages.append(message)
        if message["type"] != "http.request":
            break
        chunk = message.get("body", b"")
        chunks.append(chunk[: window - size + 64])  # a token (47 bytes) across the edge
        size += len(chunk)
        if not message.get("more_body", False):
            break
    return messages, b"".join(chunks)


def replayed(messages: list[Message], receive: Receive) -> Receive:
    """receive() that gives messages first, then the rest from receive."""
    pending = list(messages)

    async def replay() -> Message:
        if pending:
            return pending.pop(0)
        return await receive()

    return replay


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


def header(scope: Scope, name: bytes) -> str | None:
    """The value of the request header name (lower-case bytes), None without one."""
    for key, value in scope.get("headers", ()):
        if key == name:
            return value.decode("latin-1")
    return None


def problem_body(status: int, slug: str, title: str, detail: str, **extra: object) -> dict:
    """An RFC 9457 problem; on a Hops path (its ``instance``) also the fields Hops reads
    every reply as (schemas.hops.reply), so the component shows the sentence as its error."""
    body = {"type": PROBLEM_BASE + slug, "title": title, "status": status, "detail": detail}
    body |= extra
    instance = extra.get("instance")
    if isinstance(instance, str) and is_hops(instance):
        body |= reply(errors=[f"{title}: {detail}"])
    return body


async def send_problem(
    send: Send,
    status: int,
    slug: str,
    title: str,
    detail: str,
    path: str,
    headers: Mapping[str, str] | None = None,
) -> None:
    """An RFC 9457 problem sent straight from a middleware, closing the connection (the
    body, if any, was not read)."""
    body = json.dumps(problem_body(status, slug, title, detail, instance=path)).encode()
    fields = {"content-type": "application/problem+json", "content-length": str(len(body))}
    fields |= {k.lower(): v for k, v in (headers or {}).items()} | {"connection": "close"}
    head = [(k.encode("latin-1"), v.encode("latin-1")) for k, v in fields.items()]
    await send({"type": "http.response.start", "status": status, "headers": head})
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
