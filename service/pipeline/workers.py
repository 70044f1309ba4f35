"""The job workers of one process: threads (settings.job_threads), each claiming and revising
jobs in turn, and one thread making the design checks that follow the revisions
(service.pipeline.revision_checks), so that a revision never waits for the checks of the
one before.

Each thread has its own lease owner name; the computes of distinct designs run at once
(design.revision is pure, the engine's cache is safe for threads). They sleep on the hub's
job wake-up (LISTEN/NOTIFY on PostgreSQL, the SQLite poller) between jobs.
"""

from __future__ import annotations

import logging
import threading

from embank.service.compute.memory import release_free_memory
from embank.service.pipeline.jobs import Queue, new_owner
from embank.service.pipeline.revisions import RevisionPipeline
from embank.service.watch.hub import EventHub

log = logging.getLogger("embank.service.pipeline.workers")


class JobWorkers:
    """Runs pending jobs through the pipeline until stopped."""

    def __init__(self, pipeline: RevisionPipeline, hub: EventHub, *, idle_wait_s: float = 1.0):
        self._pipeline = pipeline
        self._hub = hub
        self._idle_wait_s = idle_wait_s
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []

    def start(self, count: int = 1) -> None:
        """count threads revising, and with them one making the checks."""
        loops: list[tuple[str, Queue]] = [(f"w{i}", "revisions") for i in range(count)]
        if count:
            loops.append(("checks", "checks"))
        for name, queue in loops:
            thread = threading.Thread(
                target=self._loop,
                args=(new_owner(name), queue),
                name=f"embank-worker-{name}",
                daemon=True,
            )
            thread.start()
            self._threads.append(thread)

    def stop(self) -> None:
        """Finish the current jobs (a job left unfinished is redone when its lease lapses)."""
        self.ask_to_stop()
        for thread in self._threads:
            thread.join(timeout=10)

    def ask_to_stop(self) -> None:
        """No new claims from here on; the jobs in progress go on (see ``stop``)."""
        self._stop.set()
        self._hub.job_wakeup.set()

    def run_once(self, owner: str | None = None) -> bool:
        """Claim and revise at most one job; False when none is due."""
        return self._pipeline.run_next(owner or new_owner("once"))

    def _loop(self, owner: str, queue: Queue) -> None:
        busy = False
        while not self._stop.is_set():
            try:
                did = self._pipeline.run_next(owner, queue=queue)
            except Exception:
                log.exception("job worker iteration failed")
                did = False
                self._stop.wait(0.5)
            if busy and not did:
                release_free_memory()  # the jobs are done: what they freed goes back
            busy = did
            if not did:
                self._hub.job_wakeup.wait(self._idle_wait_s)
                self._hub.job_wakeup.clear()
