"""The process's one reader of the events table: recent events of the watched sites, in memory.

Every SSE stream and long-poll of a process reads from here instead of the database. The
hub's listener thread (LISTEN/NOTIFY on PostgreSQL, the poll on SQLite) calls ``refresh``
when events arrive: ONE query reads the new events of every watched site, then the hub
wakes its waiters, which look here. A site is watched from its first stream or long-poll on.

Why per site: ids of one site commit in increasing order (the site lock, service.watch.hub),
so reading ``id > last`` per site never misses a row; ids of different sites may commit
out of order, so one global "after id" could. A feed keeps the last ``capacity`` events of
its site; a reader that is further behind (a resume with an old Last-Event-ID) reads the
database once and is then served from here. Each event is encoded as its SSE frame once, here
in the listener thread, not once per stream on the event loop.
"""

from __future__ import annotations

import json
import threading
from collections import deque
from dataclasses import dataclass, field

from sqlalchemy import and_, func, or_, select

from embank.service.storage import models
from embank.service.storage.db import Database
from embank.service.storage.event_sentences import sentence_of


@dataclass(frozen=True, slots=True)
class FeedEvent:
    """One event row with its Server-Sent Events frame, encoded once for every stream."""

    id: int
    kind: str
    payload: dict
    frame: bytes


def feed_event(event_id: int, kind: str, payload: dict) -> FeedEvent:
    """The event with its SSE frame: ``id``, ``event`` and one ``data`` line of JSON, the
    payload's fields and the event's line in words (``sentence``, the site page shows it)."""
    data = json.dumps({**payload, "sentence": sentence_of(kind, payload)})
    frame = f"id: {event_id}\nevent: {kind}\ndata: {data}\n\n".encode()
    return FeedEvent(int(event_id), kind, payload, frame)


@dataclass
class _SiteFeed:
    floor: int  # every event of the site with an id above this is in `events` or was dropped
    last: int  # the highest id read
    events: deque[FeedEvent] = field(default_factory=deque)


class EventFeed:
    """Recent events per watched site; thread-safe."""

    def __init__(self, db: Database, *, capacity: int = 2000):
        self._db = db
        self._capacity = capacity
        self._lock = threading.Lock()
        self._feeds: dict[int, _SiteFeed] = {}
        self._site_ids: dict[str, int] = {}  # sites are never renamed nor deleted

    def site_id(self, name: str) -> int | None:
        with self._lock:
            return self._site_ids.get(name)

    def remember_site(self, name: str, site_id: int) -> None:
        with self._lock:
            self._site_ids[name] = site_id

    def watched(self, site_id: int) -> int | None:
        """The newest id known of a watched site; None when the site is not watched yet."""
        with self._lock:
            feed = self._feeds.get(site_id)
            return None if feed is None else feed.last

    def lookup_site(self, name: str) -> int | None:
        """The id of the site named name, from memory or the database (None: no such site)."""
        site_id = self.site_id(name)
        if site_id is not None:
            return site_id
        with self._db.read() as session:
            site_id = session.execute(
                select(models.Site.id).where(models.Site.name == name)
            ).scalar_one_or_none()
        if site_id is not None:
            self.remember_site(name, int(site_id))
        return site_id

    def watch(self, site_id: int) -> int:
        """Watch a site (reading its newest id once when it is new); its newest id known here."""
        known = self.watched(site_id)
        if known is not None:
            return known
        with self._db.read() as session:
            latest = session.execute(
                select(func.coalesce(func.max(models.Event.id), 0)).where(
                    models.Event.site_id == site_id
                )
            ).scalar_one()
        with self._lock:
            new = site_id not in self._feeds
            feed = self._feeds.setdefault(site_id, _SiteFeed(int(latest), int(latest)))
            last = feed.last
        if new:
            self.refresh()  # an event whose wake-up came before the site was watched
        return last

    def after(self, site_id: int, after_id: int, *, limit: int = 500) -> list[FeedEvent] | None:
        """Events of a watched site after after_id, oldest first; None when this feed does not
        reach back that far (the caller reads the database)."""
        with self._lock:
            feed = self._feeds.get(site_id)
            if feed is None or after_id < feed.floor:
                return None
            found = []
            for row in reversed(feed.events):  # ids increase: only the new ones are looked at
                if row.id <= after_id:
                    break
                found.append(row)
        found.reverse()
        return found[:limit]

    def refresh(self) -> int:
        """Read the new events of every watched site in one query; the number read."""
        with self._lock:
            marks = {site: feed.last for site, feed in self._feeds.items()}
        if not marks:
            return 0
        clauses = [
            and_(models.Event.site_id == site, models.Event.id > last)
            for site, last in marks.items()
        ]
        with self._db.read() as session:
            rows = session.execute(
                select(
                    models.Event.id, models.Event.site_id, models.Event.kind, models.Event.payload
                )
                .where(or_(*clauses))
                .order_by(models.Event.id)
            ).all()
        encoded = [
            (site, feed_event(event_id, kind, payload)) for event_id, site, kind, payload in rows
        ]
        with self._lock:
            for site, row in encoded:
                feed = self._feeds[site]
                if row.id <= feed.last:
                    continue  # a concurrent refresh got it first
                feed.events.append(row)
                feed.last = row.id
                while len(feed.events) > self._capacity:
                    feed.floor = feed.events.popleft().id
        return len(rows)
