"""The token before the body: a request that carries a body is answered 401 before a byte
of it is read when it names no valid token (``TokenBeforeBodyMiddleware``).

The routes still check the role and the site; this only keeps an anonymous client from
making the service read, hold and parse its body. A Hops solve without an Authorization
header carries its token as the ``token`` input, which Hops sends first (routes/hops.py
lists it first on every component): only its first ``hops_token_window_bytes`` are read and
searched for a valid token before the rest is.
"""

from __future__ import annotations

import re

from starlette.types import ASGIApp, Receive, Scope, Send

from embank.service.auth import TOKEN_PREFIX
from embank.service.errors import ServiceError, Unauthorized
from embank.service.http.context import principal_of
from embank.service.http.limits import header, is_hops, read_head, replayed, send_problem

BODILESS = frozenset({"GET", "HEAD", "OPTIONS"})  # a body on these is never read
TOKEN_TEXT = re.compile(re.escape(TOKEN_PREFIX).encode() + rb"[A-Za-z0-9_-]{16,128}")
MAX_CANDIDATES = 4  # tokens of the window tried (one is the token input)
COMPUTE_KEY = b"rhinocomputekey"  # Hops' API key setting, sent as this header (RemoteDefinition)


def authorization(scope: Scope) -> str | None:
    """The request's Authorization header; on a Hops path without one, ``Bearer <key>`` of
    the RhinoComputeKey header Hops sends when its API key setting is set."""
    value = header(scope, b"authorization")
    key = header(scope, COMPUTE_KEY) if value is None and is_hops(scope.get("path", "")) else None
    return f"Bearer {key.strip()}" if key else value


def has_body(scope: Scope) -> bool:
    """Whether the request declares a body: a Content-Length above 0, or chunked."""
    if scope.get("method", "GET") in BODILESS:
        return False
    length = header(scope, b"content-length")
    if length is not None:
        return length.strip() not in ("", "0")
    return header(scope, b"transfer-encoding") is not None


class TokenBeforeBodyMiddleware:
    """Pure ASGI: a request with a body and without a valid token gets the 401 problem
    without its body being read (a Hops solve: past its token window)."""

    def __init__(self, app: ASGIApp):
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or not has_body(scope):
            await self.app(scope, receive, send)
            return
        ctx = scope["app"].state.ctx
        given = authorization(scope)
        try:
            if given is None and is_hops(scope.get("path", "")):
                receive = await _hops_token(ctx, scope, receive)
            else:
                await principal_of(ctx, given)
        except ServiceError as exc:  # 401; 408 or 413 while the Hops window was read
            await send_problem(
                send,
                exc.status,
                exc.slug,
                exc.title,
                exc.detail,
                scope.get("path", ""),
                exc.headers,
            )
            return
        await self.app(scope, receive, send)


async def _hops_token(ctx, scope: Scope, receive: Receive) -> Receive:
    """The receive of the whole body once a valid token is found in its window (or the
    service needs none: --insecure-dev); Unauthorized else."""
    if ctx.verifier.cached(None) is not None:
        return receive
    window = ctx.settings.hops_token_window_bytes
    messages, head = await read_head(receive, window)
    for token in list(dict.fromkeys(TOKEN_TEXT.findall(head)))[:MAX_CANDIDATES]:
        try:
            await principal_of(ctx, f"Bearer {token.decode('ascii')}")
        except Unauthorized:
            continue
        return replayed(messages, receive)
    raise Unauthorized(
        "no valid token: a Hops solve carries it in its 'token' input within the first "
        f"{window:,} bytes of the body (hops_token_window_bytes; Hops sends it first), or "
        "in an 'Authorization: Bearer <token>' header"
    )
