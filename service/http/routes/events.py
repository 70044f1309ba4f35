"""Server-Sent Events of a site: revision, progress, survey and job_failed events from the table."""

from __future__ import annotations

import json
import time

from fastapi import APIRouter, Depends, Header, Query, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import StreamingResponse

from embank.service.auth import Principal
from embank.service.errors import PROBLEM_BASE, ServiceError
from embank.service.http.context import Context, get_context, get_principal
from embank.service.http.routes.params import SiteName
from embank.service.storage.event_sentences import sentence_of
from embank.service.storage.queries import event_rows
from embank.service.watch.access import StreamAccess
from embank.service.watch.feed import FeedEvent, feed_event

router = APIRouter(prefix="/v1/sites/{site}", tags=["events"])
HEARTBEAT_S = 15.0


@router.get(
    "/events",
    response_class=StreamingResponse,
    responses={200: {"content": {"text/event-stream": {}}, "description": "an SSE stream"}},
)
async def stream_events(
    site: SiteName,
    request: Request,
    after: int | None = Query(
        default=None, ge=0, le=2**62, description="resume after this event id"
    ),
    max_events: int | None = Query(
        default=None, ge=1, le=100_000, description="close after this many events"
    ),
    last_event_id: str | None = Header(default=None),
    ctx: Context = Depends(get_context),
    who: Principal = Depends(get_principal),
) -> StreamingResponse:
    """SSE: every event of the site after ``after`` (or Last-Event-ID; default: from now on)."""
    who.require("read", site)
    site_id, latest = await ctx.hub.watch_site(site)
    start = after
    if (
        start is None
        and last_event_id
        and last_event_id.strip().isdigit()
        and len(last_event_id.strip()) <= 18
    ):
        start = int(last_event_id.strip())
    if start is None:
        start = latest
    access = StreamAccess(ctx, request.headers.get("authorization"), site)
    return StreamingResponse(
        _stream(ctx, request, access, site_id, start, max_events),
        media_type="text/event-stream",
        headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"},
    )


async def _stream(
    ctx: Context,
    request: Request,
    access: StreamAccess,
    site_id: int,
    after: int,
    max_events: int | None,
):
    """The events from the process's feed (service.watch.feed), their frames encoded there
    once and sent as one chunk per wake-up; from the table only while the stream is further
    behind than the feed reaches (a resume). A token revoked meanwhile ends the stream with
    an ``unauthorized`` event (service.watch.access).

    A client that leaves cancels the stream (Starlette listens for the disconnect beside it,
    ASGI spec < 2.4); the check at each heartbeat is the backstop for a server that does not.
    """
    sent = 0
    last_beat = time.monotonic()
    yield b"retry: 2000\n\n"
    while True:
        try:
            await access.check()
        except ServiceError as exc:
            yield access_ended_frame(exc)
            return
        version = ctx.hub.version
        rows = ctx.hub.feed.after(site_id, after)
        if rows is None:
            rows = await run_in_threadpool(_read, ctx, site_id, after)
        if max_events is not None:
            rows = rows[: max_events - sent]
        if rows:
            after = rows[-1].id
            sent += len(rows)
            yield b"".join(row.frame for row in rows)
            if max_events is not None and sent >= max_events:
                return
        if ctx.hub.closing:
            return  # the server is stopping: a clean end of the stream
        if time.monotonic() - last_beat > HEARTBEAT_S:
            if await request.is_disconnected():
                return
            last_beat = time.monotonic()
            yield b": keep-alive\n\n"
        if not rows:
            beat_in_s = HEARTBEAT_S - (time.monotonic() - last_beat)
            await ctx.hub.wait(min(beat_in_s, access.due_in_s()), since_version=version)


def access_ended_frame(exc: ServiceError) -> bytes:
    """The last frame of a stream whose token may no longer read: ``unauthorized`` (or
    ``forbidden``) with the problem as its data, and no id (a resume starts after the last
    event sent)."""
    problem = {
        "type": PROBLEM_BASE + exc.slug,
        "title": exc.title,
        "status": exc.status,
        "detail": exc.detail,
    }
    problem["sentence"] = sentence_of(exc.slug, problem)
    return f"event: {exc.slug}\ndata: {json.dumps(problem)}\n\n".encode()


def _read(ctx: Context, site_id: int, after: int) -> list[FeedEvent]:
    with ctx.db.read() as session:
        return [feed_event(*row) for row in event_rows(session, site_id, after)]
