"""Revision computes in child processes: N workers of one process use N cores.

Why: a warm 1 M-cell revision and its design checks (service.pipeline.revision_work) spend most of
their CPU time holding the GIL (the checks' hydrology: scipy's connected components,
``np.add.at`` and fancy indexing in ``terrain.hydrology``; py-spy ``--gil``,
docs/service.md, "What the figures taught"), so two worker threads of one process compute
one revision at a time, each at half speed.

``ProcessComputeEngine`` is a DesignEngine that runs ``compute`` in one of ``processes``
child processes (each loads the engine named by ``Settings.design_engine`` once and keeps
its RevisionCache warm). A revision's whole CPU work goes there in one call
(``revision_work``: compute, progress and check report, so the maps cross once each way),
and so does the check report of a stored revision (the checks' hydrology holds the GIL as
well). Everything else (parse, exports, pictures, the checks route's PNG) runs in this
process. A compute goes to an idle child that has computed the same spec (its section model
is cached there), else to the idle child that has computed the fewest. A child that dies (a
revision that kills its process) is replaced, and the compute raises ``ComputeCrashed``
for the pipeline to retry or fail the job like any crash.

Arguments and results cross with their arrays in shared memory (service.compute.transport):
a memfd each way per child, so the maps are copied once on each side instead of pickled
through the executor's pipe. Where that is not to be had (not Linux) they go by the pipe.

The children end with the server: ``close`` terminates them (a compute in progress is
abandoned, so SIGTERM ends the service within its grace period), and each child watches its
parent and exits when the parent is gone (a SIGKILL of the server leaves no orphan: the
pool's queues hold both pipe ends in the child, so it would otherwise wait forever).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import multiprocessing
import os
import signal
import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from datetime import datetime
from typing import TYPE_CHECKING, Literal, TypeVar, TypeVarTuple, Unpack, cast

import numpy as np

from embank.service.compute.memory import keep_heap_for_repeated_work
from embank.service.compute.orphan_watch import watch_parent
from embank.service.compute.transport import Inbox, Outbox, Packed, open_outbox
from embank.service.pipeline.engine import (
    CACHED_SPECS,
    CheckReport,
    ComputeStopped,
    DesignEngine,
    PictureKind,
    PictureMaps,
    SpecSummary,
    StoredRevision,
    load_engine,
)
from embank.service.pipeline.revision_work import RevisionWork, work_here
from embank.terrain.elevation_map import ElevationMap

if TYPE_CHECKING:
    from embank.design.result import RevisionResult
    from embank.design.spec_fields import SpecDocument

R = TypeVar("R")
Args = TypeVarTuple("Args")

_ENGINE_IN_CHILD: list[DesignEngine] = []  # the child process's own engine (one per child)
_CHANNEL_IN_CHILD: list[tuple[Inbox, Outbox]] = []  # the child's end of its transport


class ComputeCrashed(RuntimeError):
    """The child process computing a revision died (it is replaced; the job is retried)."""


PARENT_POLL_S = 0.5  # how often a child looks whether its server still lives


@dataclass(frozen=True)
class _Call:
    """fn(*args), sent to a child through the transport."""

    fn: Callable[..., object]
    args: tuple[object, ...]


def _start_child(engine_path: str, parent_outbox: str | None) -> None:
    watch_parent(PARENT_POLL_S, exit_code=0)
    keep_heap_for_repeated_work()  # each revision reuses the last one's pages
    _ENGINE_IN_CHILD.append(load_engine(engine_path))
    outbox = open_outbox("embank-from-child") if parent_outbox is not None else None
    if outbox is None or parent_outbox is None:
        return
    try:
        _CHANNEL_IN_CHILD.append((Inbox(parent_outbox), outbox))
    except OSError:  # /proc/<parent>/fd not open to this process: use the pipe
        outbox.close()


def _hello() -> tuple[int, str | None]:
    """(this child's pid, the path of its outbox; None when it has no transport)."""
    return os.getpid(), _CHANNEL_IN_CHILD[0][1].path if _CHANNEL_IN_CHILD else None


def _run_packed(packed: Packed) -> Packed:
    """A call whose arguments and result cross through the transport."""
    inbox, outbox = _CHANNEL_IN_CHILD[0]
    call = inbox.load(packed)
    if not isinstance(call, _Call):
        raise TypeError(f"a compute child takes a _Call, got {type(call).__name__}")
    return outbox.dump(call.fn(*call.args))


def _compute_in_child(
    spec_doc: SpecDocument, original: ElevationMap, current: ElevationMap
) -> RevisionResult:
    return _ENGINE_IN_CHILD[0].compute(spec_doc, original, current)


def _check_report_in_child(spec_doc: SpecDocument, revision: StoredRevision) -> CheckReport:
    return _ENGINE_IN_CHILD[0].check_report(spec_doc, **revision)


def _work_in_child(
    spec_doc: SpecDocument, original: ElevationMap, current: ElevationMap
) -> RevisionWork:
    return work_here(_ENGINE_IN_CHILD[0], spec_doc, original, current)


def _warm() -> None:
    """Import the design package in the child before the first job needs it."""
    import embank.design.revision  # noqa: F401


class _Child:
    def __init__(self, engine_path: str):
        self._outbox = open_outbox("embank-to-child")
        self._inbox: Inbox | None = None
        self.executor = ProcessPoolExecutor(
            max_workers=1,
            mp_context=multiprocessing.get_context("spawn"),  # no fork of a threaded server
            initializer=_start_child,
            initargs=(engine_path, None if self._outbox is None else self._outbox.path),
        )
        self.executor.submit(_warm)
        self._hello = self.executor.submit(_hello)
        self.keys: OrderedDict[str, None] = OrderedDict()  # specs computed, the latest last

    def call(self, fn: Callable[[*Args], R], *args: *Args) -> R:
        """fn(*args) in the child, through the transport when both ends have it."""
        _, path = self._hello.result()
        if path is not None and self._outbox is not None and self._inbox is None:
            try:
                self._inbox = Inbox(path)
            except OSError:  # the child's memfd is not open to this process: use the pipe
                self.close_transport()
        if self._inbox is None or self._outbox is None:
            return self.executor.submit(fn, *args).result()
        packed = self.executor.submit(_run_packed, self._outbox.dump(_Call(fn, args))).result()
        return cast(R, self._inbox.load(packed))  # what fn returned, unpickled

    def computed(self, key: str) -> None:
        self.keys[key] = None
        self.keys.move_to_end(key)
        while len(self.keys) > CACHED_SPECS:
            self.keys.popitem(last=False)

    def end(self) -> None:
        """Stop the child now, a compute in progress or not."""
        self.executor.shutdown(wait=False, cancel_futures=True)
        hello = self._hello
        if hello.done() and not hello.cancelled() and hello.exception() is None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(hello.result()[0], signal.SIGTERM)

    def close_transport(self) -> None:
        """Unmap and close both memfds (once no call of this child is in progress)."""
        for end in (self._outbox, self._inbox):
            if end is not None:
                end.close()
        self._outbox = self._inbox = None


class ProcessComputeEngine:
    """The engine named engine_path, its computes in `processes` child processes."""

    def __init__(self, engine_path: str, *, processes: int):
        if processes < 1:
            raise ValueError(f"processes must be >= 1, got {processes}")
        self._path = engine_path
        self._local = load_engine(engine_path)
        self.makes_checks = hasattr(self._local, "check_report")  # revision_checks.makes_checks
        self._idle = [_Child(engine_path) for _ in range(processes)]
        self._busy: list[_Child] = []
        self._free = threading.Condition()
        self._closed = False

    def compute(
        self, spec_doc: SpecDocument, original: ElevationMap, current: ElevationMap
    ) -> RevisionResult:
        return self._in_child(_spec_key(spec_doc), _compute_in_child, spec_doc, original, current)

    def revision_work(
        self, spec_doc: SpecDocument, original: ElevationMap, current: ElevationMap
    ) -> RevisionWork:
        """service.pipeline.revision_work in one call to a child: compute and progress, the
        maps sent there once and the revision's stored form sent back once."""
        return self._in_child(_spec_key(spec_doc), _work_in_child, spec_doc, original, current)

    def check_report(
        self, spec_doc: SpecDocument, **revision: Unpack[StoredRevision]
    ) -> CheckReport:
        """The design checks of a stored revision (service.pipeline.revision_checks), in a child too:
        their hydrology holds the GIL most of its time, as the compute does."""
        return self._in_child(_spec_key(spec_doc), _check_report_in_child, spec_doc, revision)

    def _in_child(self, key: str, fn: Callable[[*Args], R], *args: *Args) -> R:
        child = self._take(key)
        try:
            result = child.call(fn, *args)
            child.computed(key)
            return result
        except BrokenProcessPool as exc:
            child.end()
            child.close_transport()
            if self._closed:
                raise ComputeStopped("the service stopped during the compute") from None
            child = self._replace(child)
            raise ComputeCrashed(f"the process computing the revision died: {exc}") from None
        except RuntimeError:
            if self._closed:  # shut down between the take and the submit
                raise ComputeStopped("the service stopped before the compute") from None
            raise
        finally:
            self._give(child)

    def close(self) -> None:
        with self._free:
            self._closed = True
            idle, busy, self._idle = self._idle, list(self._busy), []
            self._free.notify_all()
        for child in idle:
            child.end()
            child.close_transport()
        for child in busy:  # their calls end now; _give closes their transport after
            child.end()

    def _replace(self, dead: _Child) -> _Child:
        new = _Child(self._path)
        with self._free:
            self._busy[self._busy.index(dead)] = new
        return new

    def _take(self, key: str) -> _Child:
        with self._free:
            while not self._idle and not self._closed:
                self._free.wait()
            if self._closed:
                raise ComputeStopped("the service stopped before the compute")
            child = self._idle.pop(_best_child(self._idle, key))
            self._busy.append(child)
            return child

    def _give(self, child: _Child) -> None:
        with self._free:
            self._busy.remove(child)
            if self._closed:
                child.end()
                child.close_transport()
                return
            self._idle.append(child)
            self._free.notify()

    # --- the rest runs here ----------------------------------------------------------
    def parse(self, spec_doc: SpecDocument) -> SpecSummary:
        return self._local.parse(spec_doc)

    def export(
        self,
        kind: str,
        desired: ElevationMap,
        part: np.ndarray | None,
        design_line_xy: np.ndarray,
        *,
        created_at: datetime | None = None,
        name: str = "desired",
        existing: ElevationMap | None = None,
        coordinates: str | None = None,
        origin_m: tuple[float, float, float] | None = None,
    ) -> bytes:
        return self._local.export(
            kind,
            desired,
            part,
            design_line_xy,
            created_at=created_at,
            name=name,
            existing=existing,
            coordinates=coordinates,
            origin_m=origin_m,
        )

    def picture(self, kind: PictureKind, **maps: Unpack[PictureMaps]) -> bytes:
        return self._local.picture(kind, **maps)

    def checks(
        self,
        fmt: Literal["json", "png"],
        spec_doc: SpecDocument,
        *,
        key: Hashable,
        **revision: Unpack[StoredRevision],
    ) -> CheckReport | bytes:
        return self._local.checks(fmt, spec_doc, key=key, **revision)


def _best_child(idle: list[_Child], key: str) -> int:
    """The index of the idle child to compute `key`: one that has computed that spec (its
    section model is warm there), else the one that has computed the fewest specs."""
    warm = [i for i, child in enumerate(idle) if key in child.keys]
    if warm:
        return warm[0]
    return min(range(len(idle)), key=lambda i: len(idle[i].keys))


def _spec_key(spec_doc: SpecDocument) -> str:
    text = json.dumps(spec_doc, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()
