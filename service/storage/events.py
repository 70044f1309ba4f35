"""The event log: events (service.storage.event_payloads: survey, survey_failed, revision,
progress, job_failed, spec, pose) as table rows with increasing ids, written in the caller's
transaction.

Per-site order: an event is inserted while its site row is locked (``FOR NO KEY UPDATE`` on
PostgreSQL, the single writer on SQLite), so ids of one site commit in increasing order and
a reader that has seen id N never misses a later-committed id below N of the same site.
Watchers learn of new rows through service.watch.hub.
"""

from __future__ import annotations

from sqlalchemy import select, text
from sqlalchemy.orm import Session

from embank.service.storage import models
from embank.service.storage.event_payloads import Event

EVENTS_CHANNEL = "embank_events"
JOBS_CHANNEL = "embank_jobs"


def lock_site(session: Session, site_id: int) -> None:
    """Take the site's row lock for the rest of the transaction (PostgreSQL; SQLite holds one writer)."""
    if session.get_bind().dialect.name == "postgresql":
        session.execute(
            select(models.Site.id).where(models.Site.id == site_id).with_for_update(key_share=True)
        )


def add_event(session: Session, site_id: int, event: Event, /) -> models.Event:
    """Insert an event in the caller's transaction (the caller holds the site lock)."""
    kind, document = event.kind, event.payload()
    row = models.Event(site_id=site_id, kind=kind, payload=document)
    session.add(row)
    session.flush()
    notify(session, EVENTS_CHANNEL, str(row.id))
    return row


def notify(session: Session, channel: str, message: str) -> None:
    """pg_notify, delivered at commit; nothing on SQLite (readers poll)."""
    if session.get_bind().dialect.name == "postgresql":
        session.execute(text("SELECT pg_notify(:c, :m)"), {"c": channel, "m": message})


def events_after(
    session: Session, site_id: int, after_id: int, *, limit: int = 500
) -> list[models.Event]:
    stmt = (
        select(models.Event)
        .where(models.Event.site_id == site_id, models.Event.id > after_id)
        .order_by(models.Event.id)
        .limit(limit)
    )
    return list(session.execute(stmt).scalars())
