"""RevisionCache: what later revisions of one design can reuse, held by whoever revises.

compute_revision is pure; a caller that revises the same design again and again (the service's
engine) creates one RevisionCache and passes it in. It keeps, each for the last few keys:

* station bands, keyed by the frame, the line and the band's width;
* band terrains (design.band_terrain: z0, the terrain and the sides of the band), keyed by
  the line, the extent fields and the original map: a moved section parameter reuses them;
* section models, keyed by the whole spec and the original map: a later survey reuses them;
* band soils (design.revision.BandSoil: the current map on the band), keyed by the band
  terrain's key and both maps: every preview on one state reuses them;
* swale sides (design.revision.SwaleSide: the swale side's heights, parts and volumes),
  keyed by the band terrain's key, the swale fields and the original map: a moved
  embankment-side or free parameter reuses them; their soil budgets on the current map
  share the band soils' LRU, keyed by the swale side's key, the swell factor and both maps;
* the narrowings of section models (design.balance.Narrowings: the model at the value the
  balance narrows at), keyed like the models, for the last NARROWED_MODELS: a later survey
  of a design skips the first evaluation's surface;
* the ponds of built surfaces (terrain.hydrology_ponds.WaterMap of a survey's filled map),
  keyed by the map alone, for the last BUILT_SURVEYS surveys: the design checks of every
  design of a site read the ponds of its survey from one filling.

An entry made on maps is confirmed bit for bit against the maps it was built on, so a hit
never depends on a hash alone. Safe for threads: two threads that miss at once
both build, and both results are equal.
"""

from __future__ import annotations

import hashlib
import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import Any

import numpy as np

from embank.design.errors import DesignError
from embank.terrain.elevation_map import ElevationMap

BUILT_SURVEYS = 2  # surveys whose ponds a cache keeps (a label per wet cell, and the map)
NARROWED_MODELS = 2  # models whose narrowing a cache keeps (a height per var cell, and more)


class RevisionCache:
    """Small LRUs of station bands, band terrains, band soils, section models, swale sides
    and the ponds of built surfaces."""

    def __init__(self, capacity: int = 4):
        if capacity < 1:
            raise DesignError(f"capacity must be >= 1, got {capacity}")
        self._capacity = capacity
        self._lock = threading.Lock()
        self._bands: OrderedDict[Hashable, Any] = OrderedDict()
        self._terrains: OrderedDict[Hashable, tuple[tuple[ElevationMap, ...], Any]] = OrderedDict()
        self._models: OrderedDict[Hashable, tuple[tuple[ElevationMap, ...], Any]] = OrderedDict()
        self._soils: OrderedDict[Hashable, tuple[tuple[ElevationMap, ...], Any]] = OrderedDict()
        self._swales: OrderedDict[Hashable, tuple[tuple[ElevationMap, ...], Any]] = OrderedDict()
        self._narrowings: OrderedDict[Hashable, tuple[tuple[ElevationMap, ...], Any]] = (
            OrderedDict()
        )
        self._built: OrderedDict[Hashable, tuple[tuple[ElevationMap, ...], Any]] = OrderedDict()

    def band(self, key: Hashable, make: Callable[[], Any]) -> Any:
        """The station band under key, made (and remembered) on a miss."""
        return self._memo(self._bands, key, make)

    def band_terrain(self, key: Hashable, original: ElevationMap, make: Callable[[], Any]) -> Any:
        """The band terrain of (key, original), made on a miss or when the heights differ."""
        return self._on_maps(self._terrains, key, (original,), make)

    def model(self, spec_key: str, original: ElevationMap, make: Callable[[], Any]) -> Any:
        """The section model of (spec_key, original), made on a miss or when the heights differ."""
        return self._on_maps(self._models, spec_key, (original,), make)

    def band_soil(
        self,
        key: Hashable,
        original: ElevationMap,
        current: ElevationMap,
        make: Callable[[], Any],
    ) -> Any:
        """The band soil of (key, original, current), made on a miss or when a map differs
        (what else is made of the current map on a band shares this LRU, under its own key)."""
        return self._on_maps(self._soils, key, (original, current), make)

    def swale(self, key: Hashable, original: ElevationMap, make: Callable[[], Any]) -> Any:
        """The swale side of (key, original), made on a miss or when the heights differ."""
        return self._on_maps(self._swales, key, (original,), make)

    def narrowings(self, spec_key: str, original: ElevationMap) -> dict:
        """The narrowings of the section model of (spec_key, original): a dict the balance
        fills (design.balance.narrowed), empty on a miss or when the heights differ."""
        return self._on_maps(self._narrowings, spec_key, (original,), dict, NARROWED_MODELS)

    def built_water(self, built: ElevationMap, make: Callable[[], Any]) -> Any:
        """The ponds of a built surface (design.checks), made on a miss or when the heights
        differ; the last BUILT_SURVEYS are kept."""
        return self._on_maps(self._built, "built water", (built,), make, BUILT_SURVEYS)

    def clear(self) -> None:
        with self._lock:
            for entries in (
                self._bands,
                self._terrains,
                self._models,
                self._soils,
                self._swales,
                self._narrowings,
                self._built,
            ):
                entries.clear()

    def _on_maps(
        self,
        entries: OrderedDict,
        key: Hashable,
        maps: tuple[ElevationMap, ...],
        make: Callable[[], Any],
        capacity: int | None = None,
    ) -> Any:
        """The entry of (key, maps): the key holds a sample of each map's heights, and a hit
        is confirmed against the kept maps (cheaper than hashing every height)."""
        bits = [m.z_m.ravel().view(np.uint32) for m in maps]
        samples = b"".join(b[:: max(1, b.size // 4096)].tobytes() for b in bits)
        frames = tuple(m.frame for m in maps)
        full_key = (key, frames, hashlib.blake2b(samples, digest_size=16).hexdigest())
        kept, value = self._memo(entries, full_key, lambda: (maps, make()), capacity)
        if any(
            k is not m and not np.array_equal(k.z_m.ravel().view(np.uint32), b)
            for k, m, b in zip(kept, maps, bits, strict=True)
        ):
            value = make()
            self._store(entries, full_key, (maps, value), capacity)
        return value

    def _memo(
        self,
        entries: OrderedDict,
        key: Hashable,
        make: Callable[[], Any],
        capacity: int | None = None,
    ) -> Any:
        with self._lock:
            value = entries.get(key)
            if value is not None:
                entries.move_to_end(key)
                return value
        value = make()  # outside the lock: a long build must not stall other designs
        self._store(entries, key, value, capacity)
        return value

    def _store(
        self, entries: OrderedDict, key: Hashable, value: Any, capacity: int | None = None
    ) -> None:
        limit = self._capacity if capacity is None else min(capacity, self._capacity)
        with self._lock:
            entries[key] = value
            entries.move_to_end(key)
            while len(entries) > limit:
                entries.popitem(last=False)
