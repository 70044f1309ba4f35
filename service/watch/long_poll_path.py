"""A short way in for long-polls of revisions, past FastAPI's routing and dependencies.

After each revision every long-poll of the design answers and asks again. Through the
whole app each re-request costs routing, parameter validation and dependencies, for every
long-poll of the design after each revision, on the event loop (bench/service.py, the
watchers section). This pure-ASGI middleware answers
``GET /v1/sites/{site}/designs/{design_id}/revisions?after=N&timeout=T`` (T > 0, ``limit``
optional) with the route's own use case (service.watch.long_poll) when it can tell the route would
do the same: the query is well formed and within the route's bounds, and the route's own
dependency (service.http.context.principal_of: the verifier's cache, or one database read shared
by the requests of that token meanwhile) finds a principal that may read the site. Anything
else, and a ServiceError (401, 403, no such site or design) raised before the answer, goes
through the app unchanged: its problem handlers make every error, here none is made.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from urllib.parse import parse_qsl

from starlette.datastructures import Headers
from starlette.responses import Response

from embank.schemas.service import MAX_ID, MAX_NUMBER, SITE_NAME_PATTERN
from embank.service.errors import ServiceError
from embank.service.http.context import principal_of
from embank.service.watch import long_poll
from embank.service.watch.access import StreamAccess

_SITE_NAME = SITE_NAME_PATTERN.removeprefix("^").removesuffix("$")  # the route's SiteName
_PATH = re.compile(rf"/v1/sites/({_SITE_NAME})/designs/([1-9][0-9]{{0,18}})/revisions")
_PLAIN_QUERY = re.compile(rb"[a-z0-9=&.]+")
_UINT = re.compile(r"[0-9]{1,10}")
_SECONDS = re.compile(r"[0-9]{1,2}(\.[0-9]{1,6})?")


@dataclass(frozen=True)
class LongPollQuery:
    """A long-poll request the short way answers."""

    site: str
    design_id: int
    after: int
    limit: int
    timeout_s: float


@dataclass(frozen=True)
class _Route:
    path: str  # the template the access log and metrics label the request with


ROUTE = _Route("/v1/sites/{site}/designs/{design_id}/revisions")


def long_poll_query(method: str, path: str, query_string: bytes) -> LongPollQuery | None:
    """The request as a long-poll within the route's bounds, or None (the app answers it)."""
    if method != "GET":
        return None
    match = _PATH.fullmatch(path)
    if match is None or int(match.group(2)) > MAX_ID:
        return None
    if _PLAIN_QUERY.fullmatch(query_string) is None:
        return None  # percent-encoded or odd characters: the app decodes them
    try:
        pairs = parse_qsl(query_string.decode("ascii"), strict_parsing=True)
    except ValueError:
        return None
    params = dict(pairs)
    if len(params) != len(pairs) or not {"after", "timeout"} <= params.keys() <= {
        "after",
        "timeout",
        "limit",
    }:
        return None
    after, limit, timeout = params["after"], params.get("limit", "100"), params["timeout"]
    if not (_UINT.fullmatch(after) and _UINT.fullmatch(limit) and _SECONDS.fullmatch(timeout)):
        return None
    query = LongPollQuery(
        match.group(1), int(match.group(2)), int(after), int(limit), float(timeout)
    )
    if (
        query.after > MAX_NUMBER
        or not 1 <= query.limit <= long_poll.MAX_LIMIT
        or not 0 < query.timeout_s <= long_poll.MAX_LONG_POLL_S
    ):
        return None
    return query


class LongPollPath:
    """Pure ASGI: long-polls of revisions answered before the router (module docstring)."""

    def __init__(self, app):
        self.app = app

    async def __call__(self, scope, receive, send):
        body = query = None
        if scope["type"] == "http":
            query = long_poll_query(scope["method"], scope["path"], scope["query_string"])
        if query is not None:
            headers = Headers(scope=scope)
            if not _has_body(headers):
                body = await _answer(scope["app"].state.ctx, headers, query)
        if body is None:
            await self.app(scope, receive, send)
            return
        scope["route"] = ROUTE
        scope["app"].state.ctx.metrics.long_poll_answers.labels("short").inc()
        await Response(body, media_type="application/json")(scope, receive, send)


async def _answer(ctx, headers: Headers, query: LongPollQuery) -> bytes | None:
    """The route's answer, or None when the token or the use case raised (the app then
    answers the request, errors included)."""
    authorization = headers.get("authorization")
    try:
        who = await principal_of(ctx, authorization)  # the route's dependency
        who.require("read", query.site)  # the route's own check
        return await long_poll.revisions_json(
            ctx,
            query.site,
            query.design_id,
            after=query.after,
            limit=query.limit,
            timeout_s=query.timeout_s,
            access=StreamAccess(ctx, authorization, query.site),
        )
    except ServiceError:
        return None


def _has_body(headers: Headers) -> bool:
    return "transfer-encoding" in headers or headers.get("content-length", "0").strip() != "0"
