"""Keep the cyclic garbage collector's full passes short in a long-running service.

A full (generation 2) collection walks every object the collector tracks. A serving process
holds some hundred and sixty thousand that live as long as it does (modules, classes,
functions, schemas, the ORM's mappers, scipy's and numpy's submodules), so each full pass
is long: bench/service.py's watchers section saw them every few seconds while 300
watchers were served, and an upload a pass fell into waited for it.

`gc.freeze` (CPython >= 3.7) moves the objects alive at that moment into a permanent
generation that no collection walks; what is allocated later is collected as before. The
server freezes once it has started (service.http.serving). It imports the modules the first
upload and revision would import lazily before that, so they are frozen too: the CLI and the
tests import them only when they need them.
"""

from __future__ import annotations

import gc
import importlib

# What the first upload (an NPY/GeoTIFF/LAS decode), revision and design check import on
# demand; with them the frozen set holds scipy's and numpy's submodules as well.
SERVING_MODULES = (
    "embank.design.revision",
    "embank.design.checks",
    "embank.service.ingest.maps_in",
    "embank.terrain.io",
)


def freeze_long_lived_objects(modules: tuple[str, ...] = SERVING_MODULES) -> int:
    """Import modules, collect once, then exempt every object still alive from later
    collections; how many objects are frozen."""
    for name in modules:
        importlib.import_module(name)
    gc.collect()
    gc.freeze()
    return gc.get_freeze_count()
