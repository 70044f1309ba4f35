"""The long-poll of a design's revisions: wait on the process's event feed, answer once for all.

``GET .../revisions?after=N&timeout=T`` waits until the design has a revision above N. The
waiting costs no database read (the hub wakes it, the feed tells whether the events hold a
revision of the design), and when a revision comes, the hundred long-polls of that design
read the table once between them (service.watch.single_flight) and get the same JSON bytes,
encoded once: not one read, model validation and serialisation per client. A long-poll
given its StreamAccess ends with its error (401) once its token is revoked while it waits
(service.watch.access).
"""

from __future__ import annotations

import time

from pydantic import TypeAdapter
from sqlalchemy import select

from embank.schemas.service import RevisionPublic
from embank.service.http.context import Context
from embank.service.http.views import revision_public
from embank.service.storage import models, store
from embank.service.watch.access import StreamAccess
from embank.service.watch.feed import FeedEvent

MAX_LONG_POLL_S = 60.0
MAX_LIMIT = 1000
NONE_NEWER = b"[]"
_ANSWER = TypeAdapter(list[RevisionPublic])


async def revisions_json(
    ctx: Context,
    site: str,
    design_id: int,
    *,
    after: int,
    limit: int,
    timeout_s: float,
    access: StreamAccess | None = None,
) -> bytes:
    """The JSON list of the design's revisions numbered above after (at most limit); with
    timeout_s > 0 waits up to that long for one. NotFound for no such site or design; what
    access.check raises once the token may no longer read the site."""
    deadline = time.monotonic() + timeout_s
    site_id, seen = await ctx.hub.watch_site(site) if timeout_s > 0 else (0, 0)
    while True:
        version = ctx.hub.version
        found = await _answer_or_none_newer(ctx, site, design_id, after, limit, version)
        while found is None:
            remaining = deadline - time.monotonic()
            if remaining <= 0 or ctx.hub.closing:
                return NONE_NEWER  # at shutdown like a timeout: the client polls again elsewhere
            if access is not None:
                remaining = min(remaining, access.due_in_s())
            await ctx.hub.wait(remaining, since_version=version)
            if access is not None:
                await access.check()
            version = ctx.hub.version
            news = ctx.hub.feed.after(site_id, seen)
            if news is None or _has_revision(news, design_id, after):
                break  # read the table: a new revision (or the feed cannot tell)
            if news:
                seen = news[-1].id
        if found is not None:
            return found


def _has_revision(events: list[FeedEvent], design_id: int, after: int) -> bool:
    """Whether the feed's events hold a revision of the design numbered above after."""
    return any(
        e.kind == "revision"
        and e.payload.get("design_id") == design_id
        and e.payload["number"] > after
        for e in events
    )


async def _answer_or_none_newer(
    ctx: Context, site: str, design_id: int, after: int, limit: int, version: int
) -> bytes | None:
    """The encoded revisions after `after`; None when there is none, from memory when the
    process's latest-number cache (voided by every event) says so."""
    known = ctx.latest.get(site, design_id)
    if known is not None and known <= after:
        return None
    answer, last_number = await ctx.reads.run(
        ("revisions", site, design_id, after, limit, version),
        _read_answer,
        ctx,
        site,
        design_id,
        after,
        limit,
    )
    ctx.latest.put(site, design_id, last_number, read_at_version=version)
    return answer


def _read_answer(
    ctx: Context, site: str, design_id: int, after: int, limit: int
) -> tuple[bytes | None, int]:
    """(the JSON of the revisions numbered above after or None when there is none, the
    design's last number); in the thread pool."""
    with ctx.db.read() as session:
        design = store.get_design(session, store.get_site(session, site), design_id)
        if design.last_number <= after:
            return None, design.last_number
        stmt = (
            select(models.Revision)
            .where(models.Revision.design_id == design.id, models.Revision.number > after)
            .order_by(models.Revision.number)
            .limit(limit)
        )
        found = [revision_public(r) for r in session.execute(stmt).scalars()]
        return _ANSWER.dump_json(found), design.last_number
