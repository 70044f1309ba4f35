"""Concurrent identical reads share one: the first caller reads, the others await its answer.

When one event wakes a hundred long-polls of one design, they would each read the same
revisions at once; keyed by what they read and the hub version they read it at, they read
once. Runs on the event loop (one thread), so the table of reads in flight needs no lock.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable, Hashable
from typing import Any, TypeVar, TypeVarTuple

from fastapi.concurrency import run_in_threadpool

R = TypeVar("R")
Args = TypeVarTuple("Args")


class SingleFlight:
    def __init__(self) -> None:
        self._running: dict[Hashable, asyncio.Future[Any]] = {}  # each key's fn's answer

    async def run(self, key: Hashable, fn: Callable[[*Args], R], *args: *Args) -> R:
        """fn(*args) in the thread pool, shared with every caller of the same key meanwhile
        (a key names one read: the same fn and args)."""
        future = self._running.get(key)
        if future is None:
            future = asyncio.ensure_future(run_in_threadpool(fn, *args))
            self._running[key] = future
            future.add_done_callback(lambda _done: self._running.pop(key, None))
        return await asyncio.shield(future)
