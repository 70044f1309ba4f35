"""The latest-revision cache never keeps a number read before an event."""

from __future__ import annotations

from embank.service.storage.db import Database
from embank.service.watch.hub import EventHub
from embank.service.watch.latest_cache import LatestCache


def _cache():
    hub = EventHub(Database("sqlite://"), poll_interval_s=1.0)
    return hub, LatestCache(hub)


def test_a_hit_until_the_next_event():
    hub, cache = _cache()
    cache.put("s", 1, 3, read_at_version=hub.version)
    assert cache.get("s", 1) == 3 and cache.get("s", 2) is None and cache.get("t", 1) is None
    hub.poke()
    assert cache.get("s", 1) is None


def test_a_value_read_before_an_event_is_not_stored():
    hub, cache = _cache()
    version = hub.version
    hub.poke()  # a revision committed while the number was being read
    cache.put("s", 1, 3, read_at_version=version)
    assert cache.get("s", 1) is None
