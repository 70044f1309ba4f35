"""The event hub: wakes this process's waiters when events or jobs arrive.

Rows are the truth (service.storage.events). A process learns that new rows exist from
PostgreSQL LISTEN/NOTIFY (channel ``embank_events``; jobs on ``embank_jobs``) or, on SQLite,
from a short poll of the database's commit counter (``PRAGMA data_version``: a few
microseconds; ``max(events.id)`` and the pending jobs are read only after a commit, so an
idle server costs next to nothing); its one listener thread then reads the new rows of
the watched sites into the process's EventFeed (service.watch.feed) and wakes the waiters,
which read there: one database read per wake-up and process, not one per SSE stream or
long-poll. So several processes against one database cooperate.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import threading

from anyio.to_thread import run_sync as run_in_threadpool
from sqlalchemy import func, select

from embank.service.errors import NotFound
from embank.service.storage import models
from embank.service.storage.db import Database
from embank.service.storage.events import EVENTS_CHANNEL, JOBS_CHANNEL
from embank.service.watch.feed import EventFeed

log = logging.getLogger("embank.service.watch.hub")


WAKE_CHUNK = 32  # waiters woken per turn of the event loop


def _set_all(events: list[asyncio.Event], start: int = 0) -> None:
    """Set the events WAKE_CHUNK at a time, one turn of the loop each: what became ready
    meanwhile runs between the chunks, not after every waiter. An upload's reply is ready
    just as its own survey event wakes 300 watchers (bench/service.py, watchers section);
    in one go it waited for all of them."""
    end = start + WAKE_CHUNK
    for event in events[start:end]:
        event.set()
    if end < len(events):
        asyncio.get_running_loop().call_soon(_set_all, events, end)


class EventHub:
    """Wakes this process's waiters (async and the job worker) when events or jobs arrive."""

    def __init__(self, db: Database, *, poll_interval_s: float):
        self._db = db
        self._poll_s = poll_interval_s
        self._version = 0
        self._lock = threading.Lock()
        self._waiters: set[tuple[asyncio.AbstractEventLoop, asyncio.Event]] = set()
        self.job_wakeup = threading.Event()
        self._stop = threading.Event()
        self._closing = threading.Event()
        self._thread: threading.Thread | None = None
        self._kick = threading.Event()  # a local commit: read the feed now (SQLite)
        self.listening = False
        self.feed = EventFeed(db)

    async def watch_site(self, name: str) -> tuple[int, int]:
        """(site id, newest event id) of a site watched from now on; NotFound for no such site.

        Answers from memory once the site is known and watched (no database read)."""
        site_id = self.feed.site_id(name)
        if site_id is None:
            site_id = await run_in_threadpool(self.feed.lookup_site, name)
            if site_id is None:
                raise NotFound(f"site {name!r} does not exist")
        last = self.feed.watched(site_id)
        if last is None:
            last = await run_in_threadpool(self.feed.watch, site_id)
        return site_id, last

    # --- waking -------------------------------------------------------------------------
    def poke(self) -> None:
        """Something changed here: void what was read before (the version) and have the
        listener read the feed now; it wakes the waiters once the new events are in it."""
        with self._lock:
            self._version += 1
        self._kick.set()

    def _wake(self) -> None:
        """Wake every waiter: ONE call into each event loop (not one per waiter), which sets
        the events of its waiters there."""
        with self._lock:
            self._version += 1
            by_loop: dict[asyncio.AbstractEventLoop, list[asyncio.Event]] = {}
            for loop, event in self._waiters:
                by_loop.setdefault(loop, []).append(event)
        for loop, events in by_loop.items():
            with contextlib.suppress(RuntimeError):  # loop closed
                loop.call_soon_threadsafe(_set_all, events)

    @property
    def waiting(self) -> int:
        """How many SSE streams and long-polls of this process wait for an event now."""
        with self._lock:
            return len(self._waiters)

    @property
    def version(self) -> int:
        """Grows at every poke: a value read from the database before a poke may be stale."""
        return self._version

    def poke_jobs(self) -> None:
        self.job_wakeup.set()

    # --- shutting down ------------------------------------------------------------------
    def close_streams(self) -> None:
        """The server is shutting down: wake every waiter, and make SSE streams and long-polls end.

        Called when the server begins to stop (``service.http.serving``), before it waits for open
        connections, and again at lifespan shutdown; idempotent.
        """
        self._closing.set()
        self._wake()

    @property
    def closing(self) -> bool:
        """True once close_streams was called: open streams and long-polls return."""
        return self._closing.is_set()

    async def wait(self, timeout_s: float, *, since_version: int | None = None) -> None:
        """Return at the next poke or after timeout_s; at once if a poke came after since_version
        or the hub is closing.

        Read ``version`` before reading the table and pass it here: a poke between that read
        and this wait is then not missed.
        """
        event = asyncio.Event()
        entry = (asyncio.get_running_loop(), event)
        with self._lock:
            if self._closing.is_set():
                return
            if since_version is not None and self._version != since_version:
                return
            self._waiters.add(entry)
        try:
            # asyncio.timeout, not wait_for: no task per wait
            with contextlib.suppress(TimeoutError):
                async with asyncio.timeout(max(timeout_s, 0.0)):
                    await event.wait()
        finally:
            with self._lock:
                self._waiters.discard(entry)

    # --- the listener thread ------------------------------------------------------------
    def start(self) -> None:
        target = self._listen_postgres if self._db.is_postgres else self._poll_sqlite
        self._thread = threading.Thread(target=target, name="embank-events", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._kick.set()
        if self._thread is not None:
            self._thread.join(timeout=5)

    def _max_event_id(self) -> int:
        with self._db.read() as session:
            return int(
                session.execute(select(func.coalesce(func.max(models.Event.id), 0))).scalar_one()
            )

    def _poll_sqlite(self) -> None:
        seen = -1
        committed = self._db.commit_counter()
        last_count: int | None = None
        while not self._stop.is_set():
            self._kick.wait(self._poll_s)
            self._kick.clear()
            try:
                count = committed()
                if count == last_count:
                    continue  # no connection committed since the last look: nothing to read
                last_count = count
                latest = self._max_event_id()
                pending = self._pending_jobs()
                if latest != seen:
                    self.feed.refresh()
            except Exception as exc:  # keep polling through a transient database error
                log.warning("event poll failed: %s", exc)
                last_count = None  # read again at the next look
                self._stop.wait(self._poll_s)
                continue
            self.listening = True
            if latest != seen:
                seen = latest
                self._wake()
            if pending:
                self.job_wakeup.set()

    def _pending_jobs(self) -> bool:
        with self._db.read() as session:
            stmt = select(models.Job.id).where(models.Job.state == "pending").limit(1)
            return session.execute(stmt).first() is not None

    def _listen_postgres(self) -> None:
        import psycopg
        from sqlalchemy.engine import make_url

        dsn = (
            make_url(self._db.url)
            .set(drivername="postgresql")
            .render_as_string(hide_password=False)
        )
        while not self._stop.is_set():
            try:
                with psycopg.connect(dsn, autocommit=True) as conn:
                    conn.execute(f"LISTEN {EVENTS_CHANNEL}")
                    conn.execute(f"LISTEN {JOBS_CHANNEL}")
                    self.listening = True
                    self.feed.refresh()  # catch up on anything missed while not listening
                    self._wake()
                    self.job_wakeup.set()
                    while not self._stop.is_set():
                        channels = self._next_notifies(conn)
                        if JOBS_CHANNEL in channels:
                            self.job_wakeup.set()
                        if EVENTS_CHANNEL in channels:
                            self.feed.refresh()
                            self._wake()
            except Exception as exc:
                self.listening = False
                log.warning("LISTEN connection lost: %s; reconnecting", exc)
                self._stop.wait(1.0)

    @staticmethod
    def _next_notifies(conn) -> set[str]:
        """The channels of the next burst of notifications (within 1 s; none: empty): a
        commit's events arrive together and are read in one refresh, waking the waiters once
        rather than once per event."""
        notes = list(conn.notifies(timeout=1.0, stop_after=1))
        if notes:
            notes += conn.notifies(timeout=0.0)  # what else has arrived already
        return {note.channel for note in notes}
