"""A site's dated timeline: its surveys (by source), revisions, spec changes and finished
design checks, oldest first, as JSON or CSV; filtered by kind, source and design, in pages."""

from __future__ import annotations

from typing import Any, Literal

from fastapi import APIRouter, Depends, Query, Request, Response

from embank.schemas.service import MAX_ID
from embank.schemas.timeline import TimelineEntry, TimelineKind, TimelinePublic, TimelineSource
from embank.service.auth import Principal
from embank.service.http.context import Context, get_context, get_principal
from embank.service.http.maps_out import MEDIA, content_disposition, negotiate
from embank.service.http.routes.params import SiteName
from embank.service.http.timeline_out import TimelineFilter, entry_of, timeline_csv
from embank.service.storage import store
from embank.service.storage.timeline import timeline_events

router = APIRouter(prefix="/v1/sites/{site}", tags=["sites"])

TIMELINE_FORMATS = ("json", "csv")
BATCH = 500  # events read at a time
MAX_SCANNED = 20 * BATCH  # events one request reads at most: a sparse filter pages on
RESPONSES: dict[int | str, dict[str, Any]] = {
    200: {"content": {MEDIA["csv"]: {"schema": {"type": "string"}}}}
}


@router.get("/timeline", response_model=TimelinePublic, responses=RESPONSES)
def get_timeline(
    site: SiteName,
    request: Request,
    kind: list[TimelineKind] | None = Query(None, description="only these kinds"),
    source: list[TimelineSource] | None = Query(
        None, description="surveys only from these sources (other kinds stay)"
    ),
    design: int | None = Query(
        None, ge=1, le=MAX_ID, description="only this design's entries (surveys stay)"
    ),
    after: int = Query(0, ge=0, le=2**62, description="entries after this event id (a page)"),
    limit: int = Query(1000, ge=1, le=5000, description="entries at most"),
    format: Literal["json", "csv"] | None = None,
    ctx: Context = Depends(get_context),
    who: Principal = Depends(get_principal),
) -> Response:
    """What happened on the site and when, oldest first: surveys (source drone, machine or
    upload), revisions, spec changes and finished design checks, each with its time (UTC,
    with the offset), the ids to link it and one sentence. The site stores no time zone
    (time_zone is null): the page shows the times in the viewer's. A page ends after
    `limit` entries or MAX_SCANNED events read; next_after (and the Link header) asks for
    the next."""
    who.require("read", site)
    fmt = negotiate(format, request.headers.get("accept"), TIMELINE_FORMATS)
    keep = TimelineFilter(
        kinds=None if kind is None else frozenset(kind),
        sources=None if source is None else frozenset(source),
        design=design,
    )
    entries, next_after = _page(ctx, site, keep, after=after, limit=limit)
    headers = {"Cache-Control": "private, no-cache"}
    if next_after is not None:
        headers["Link"] = f'<{request.url.include_query_params(after=next_after)}>; rel="next"'
    if fmt == "csv":
        headers["Content-Disposition"] = content_disposition(f"{site}-timeline", "csv")
        return Response(timeline_csv(entries), media_type=MEDIA["csv"], headers=headers)
    body = TimelinePublic(site=site, time_zone=None, entries=entries, next_after=next_after)
    return Response(body.model_dump_json(), media_type=MEDIA["json"], headers=headers)


def _page(
    ctx: Context, site: str, keep: TimelineFilter, *, after: int, limit: int
) -> tuple[list[TimelineEntry], int | None]:
    """(the entries kept after event `after`, the event id to go on after; None at the end).
    NotFound for an unknown site, or a design filter naming no design of it."""
    entries: list[TimelineEntry] = []
    cursor = after
    with ctx.db.read() as session:
        site_row = store.get_site(session, site)
        if keep.design is not None:
            store.get_design(session, site_row, keep.design)
        for _ in range(MAX_SCANNED // BATCH):
            events = timeline_events(session, site_row, after=cursor, limit=BATCH)
            for event in events:
                cursor = event.event_id
                entry = entry_of(site, event)
                if keep.keeps(entry):
                    entries.append(entry)
                    if len(entries) == limit:
                        return entries, cursor
            if len(events) < BATCH:
                return entries, None
    return entries, cursor
