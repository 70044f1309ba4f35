"""Request bodies parsed off the event loop, in a few threads, and bounded in depth.

* ``json_document(body)``: the JSON value of a body, or Unprocessable naming the limit when
  it nests deeper than ``MAX_JSON_DEPTH`` (a body deeper than the parser's recursion gets
  the same 422): pure, for a thread.
* ``off_loop(scope, fn, *args)``: fn in one of ``parse_threads`` threads of the app, so a
  large or hostile body never holds the event loop (and /healthz) while it is parsed.
* ``BodyRoute``: the route class of every router whose routes take a JSON body; its body
  is parsed with ``json_document`` and validated as the route's model in ``off_loop``, and
  FastAPI takes the model as it is (FastAPI's documented custom route class, "Custom
  Request and APIRoute class").
"""

from __future__ import annotations

import json
from collections.abc import Callable, Coroutine
from typing import Any, TypeVar

import anyio
import anyio.to_thread
from fastapi import Request, Response
from fastapi.exceptions import RequestValidationError
from fastapi.routing import APIRoute
from starlette.types import Scope

from embank.schemas.maps import MAX_JSON_DEPTH
from embank.service.errors import Unprocessable

T = TypeVar("T")


class BodyTooDeep(Unprocessable):
    slug, title = "json-too-deep", "JSON nests too deeply"


def json_document(body: bytes | str, *, max_depth: int = MAX_JSON_DEPTH) -> Any:
    """The JSON value of body; BodyTooDeep when it nests deeper than max_depth levels.

    Raises json.JSONDecodeError (a ValueError) for text that is not JSON.
    """
    try:
        value = json.loads(body)
    except RecursionError:
        raise BodyTooDeep(
            "body: the JSON nests too deeply for the parser (documents may nest at most "
            f"{max_depth} levels, MAX_JSON_DEPTH)"
        ) from None
    if _depth_over(value, max_depth):
        raise BodyTooDeep(
            f"body: the JSON nests deeper than {max_depth} levels (documents may nest at most "
            f"{max_depth} levels, MAX_JSON_DEPTH)"
        )
    return value


def _depth_over(value: Any, max_depth: int) -> bool:
    """Whether a list or object lies more than max_depth containers deep (the outermost
    one is level 1); iterative, so no depth the parser gave can overflow it."""
    stack = [(value, 1)] if isinstance(value, (dict, list)) else []
    while stack:
        container, depth = stack.pop()
        if depth > max_depth:
            return True
        children = container.values() if isinstance(container, dict) else container
        stack.extend((c, depth + 1) for c in children if isinstance(c, (dict, list)))
    return False


async def off_loop(scope: Scope, fn: Callable[..., T], *args: Any) -> T:
    """fn(*args) in a thread, at most ``parse_threads`` of them at once per app."""
    state = scope["app"].state
    limiter = getattr(state, "parse_limiter", None)
    if limiter is None:
        limiter = state.parse_limiter = anyio.CapacityLimiter(state.ctx.settings.parse_threads)
    return await anyio.to_thread.run_sync(fn, *args, limiter=limiter)


class BodyRequest(Request):
    """A request whose ``json()`` is parsed by json_document in a parse thread."""

    async def json(self) -> Any:
        if not hasattr(self, "_json"):
            self._json = await off_loop(self.scope, json_document, await self.body())
        return self._json

    async def validate_as(self, field: Any) -> None:
        """Parse the JSON body and validate it as field's model in a parse thread, so that
        FastAPI takes the model as it is: validation (check_storable walks every value in
        Python) stays off the event loop too. RequestValidationError as FastAPI's own."""
        body = await self.body()
        if not body:
            return
        try:
            value, errors = await off_loop(self.scope, _validated, body, field)
        except ValueError:  # not JSON: FastAPI's own json() answers it
            return
        if errors:
            raise RequestValidationError(errors)
        self._json = value


def _validated(body: bytes, field: Any) -> tuple[Any, list]:
    return field.validate(json_document(body), {}, loc=("body",))


class BodyRoute(APIRoute):
    """A route whose JSON body FastAPI reads, and validates, through BodyRequest."""

    def get_route_handler(self) -> Callable[[Request], Coroutine[Any, Any, Response]]:
        handler = super().get_route_handler()
        field = self.body_field if len(self.dependant.body_params) == 1 else None

        async def bounded(request: Request) -> Response:
            request = BodyRequest(request.scope, request.receive)
            if field is not None and _is_json(request.headers.get("content-type")):
                await request.validate_as(field)
            return await handler(request)

        return bounded


def _is_json(content_type: str | None) -> bool:
    media = (content_type or "").split(";")[0].strip().lower()
    return media == "application/json" or (
        media.startswith("application/") and media.endswith("+json")
    )
