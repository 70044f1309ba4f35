"""The newest revision of each design (its number, or its number and ETag), cached per
process between events.

Every revision is committed together with its events, and every process learns of new
events (LISTEN/NOTIFY, or the SQLite poll) and pokes its EventHub; a poke bumps the hub's
version, which voids every entry. An entry read before a poke is never stored after it,
so the cache never outlives the database state it was read from by more than the event
latency. It makes the 304 answer of ``revisions/latest`` a dictionary lookup.
"""

from __future__ import annotations

import threading
from typing import Generic, TypeVar

from embank.service.watch.hub import EventHub

V = TypeVar("V")

MAX_ENTRIES = 10_000


class LatestCache(Generic[V]):
    def __init__(self, hub: EventHub):
        self._hub = hub
        self._lock = threading.Lock()
        self._entries: dict[tuple[str, int], tuple[int, V]] = {}  # key -> (version, value)

    def get(self, site: str, design_id: int) -> V | None:
        """The cached value, or None when unknown or voided by an event."""
        with self._lock:
            hit = self._entries.get((site, design_id))
        if hit is None or hit[0] != self._hub.version:
            return None
        return hit[1]

    def put(self, site: str, design_id: int, value: V, *, read_at_version: int) -> None:
        """Store a value read from the database when no event came in since the read began."""
        with self._lock:
            if read_at_version != self._hub.version:
                return
            if len(self._entries) >= MAX_ENTRIES:
                self._entries.clear()
            self._entries[(site, design_id)] = (read_at_version, value)
