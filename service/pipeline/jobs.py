"""The durable job table: claims with a lease, lease renewal, and the end of a job.

A job (design, survey, cause) goes ``pending -> running -> done | failed``. A claim is its
own short write transaction: it sets ``running``, a lease (``lease_owner``, ``lease_until``)
and counts the attempt, and commits BEFORE the compute starts; the compute then runs
outside any write transaction (service.pipeline.revisions) while a heartbeat renews the lease. A
process killed during a compute leaves the job ``running`` with a lease that expires; the
next claim takes it again and counts another attempt, and a job claimed ``max_attempts``
times without finishing ends ``failed`` with a ``job_failed`` event instead of running
again, so a revision that kills its process cannot crash-loop the service.

Which job: the oldest claimable job (pending, or running with an expired lease) whose
design has no older unfinished job of its queue, so a design's revisions follow its surveys
in order and two designs run at once. A design has two queues: its revisions, and the
design checks that follow each stored revision (cause ``checks``,
service.pipeline.revision_checks). A revision never waits for the checks of the one before,
and the checks of a design are made in the order of its revisions. PostgreSQL: ``FOR NO KEY UPDATE SKIP LOCKED`` so concurrent
claims of several processes pass over each other; SQLite: the claim runs under
``BEGIN IMMEDIATE``, the single writer, so it cannot race.
"""

from __future__ import annotations

import logging
import os
import socket
import threading
import uuid
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from typing import Literal

from sqlalchemy import and_, exists, func, or_, select, update
from sqlalchemy.orm import Session, aliased

from embank.service.pipeline import revision_checks
from embank.service.storage import models
from embank.service.storage.db import Database
from embank.service.storage.event_payloads import JobFailedEvent
from embank.service.storage.events import add_event, lock_site

log = logging.getLogger("embank.service.pipeline.jobs")
JobState = Literal["pending", "running", "done", "failed"]
EndState = Literal["done", "failed"]  # the states a job ends in
UNFINISHED: tuple[JobState, ...] = ("pending", "running")
Queue = Literal["revisions", "checks"]  # the jobs a worker claims (None: either)


@dataclass(frozen=True)
class Claim:
    """A job this worker holds the lease of (committed)."""

    job_id: int
    owner: str
    attempt: int
    cause: str = "survey"  # the job's: "survey", "design", "spec" or models.CHECKS_CAUSE


def new_owner(name: str = "worker") -> str:
    """A lease owner name, unique per worker: host, pid, name and a random suffix."""
    return f"{socket.gethostname()[:40]}:{os.getpid()}:{name}:{uuid.uuid4().hex[:8]}"


def now_utc() -> datetime:
    return datetime.now(UTC)


def claim_next(
    session: Session, owner: str, *, lease_s: float, max_attempts: int, queue: Queue | None = None
) -> Claim | None:
    """Claim the next job for owner in the caller's (write) transaction; None when none is due.

    queue: only revision jobs, or only checks jobs. Jobs found claimed max_attempts times
    already (their workers died) end failed with a job_failed event on the way.
    """
    while True:
        job = _next_claimable(session, queue)
        if job is None:
            return None
        if job.attempts >= max_attempts:
            fail_job(
                session,
                job,
                f"the revision stopped its worker {job.attempts} times without finishing "
                f"(a crash or a kill during the compute); not retried",
            )
            continue
        job.state = "running"
        job.lease_owner = owner
        job.lease_until = now_utc() + timedelta(seconds=lease_s)
        job.attempts += 1
        session.flush()
        return Claim(job.id, owner, job.attempts, job.cause)


def _next_claimable(session: Session, queue: Queue | None) -> models.Job | None:
    now = now_utc()
    older = aliased(models.Job)
    checks = models.CHECKS_CAUSE
    same_queue = or_(
        and_(older.cause == checks, models.Job.cause == checks),
        and_(older.cause != checks, models.Job.cause != checks),
    )
    due = or_(
        models.Job.state == "pending",
        (models.Job.state == "running") & (models.Job.lease_until < now),
    )
    oldest = (
        select(models.Job.id)
        .where(
            due,
            ~exists().where(
                older.design_id == models.Job.design_id,
                older.state.in_(UNFINISHED),
                older.id < models.Job.id,
                same_queue,
            ),
        )
        .order_by(models.Job.id)
        .limit(1)
    )
    if queue is not None:
        is_checks = models.Job.cause == checks
        oldest = oldest.where(is_checks if queue == "checks" else ~is_checks)
    if session.get_bind().dialect.name == "postgresql":
        oldest = oldest.with_for_update(skip_locked=True, key_share=True, of=models.Job)
    job_id = session.execute(oldest).scalar_one_or_none()
    return None if job_id is None else session.get(models.Job, job_id)


def claim_new(session: Session, job: models.Job, owner: str, *, lease_s: float) -> None:
    """A job inserted already claimed by owner (design creation runs its revision 1 itself)."""
    job.state = "running"
    job.lease_owner = owner
    job.lease_until = now_utc() + timedelta(seconds=lease_s)
    job.attempts = 1


def held_job(session: Session, claim: Claim) -> models.Job | None:
    """The claimed job, row-locked, when the claim still holds it (not taken over, not ended)."""
    stmt = select(models.Job).where(models.Job.id == claim.job_id)
    if session.get_bind().dialect.name == "postgresql":
        stmt = stmt.with_for_update(key_share=True)
    job = session.execute(stmt).scalar_one_or_none()
    if job is None or job.state != "running" or job.lease_owner != claim.owner:
        return None
    return job


def finish_job(job: models.Job, state: EndState, error: str | None) -> None:
    job.state = state
    job.error = error
    job.finished_at = now_utc()
    job.lease_owner = None
    job.lease_until = None


def fail_job(
    session: Session, job: models.Job, reason: str, *, removes_design: bool = False
) -> None:
    """End a job failed with reason and a job_failed event of its site.

    A new design whose revision-1 job this was (cause "design", no revision yet) is marked
    ``failed`` with it: it gets no later revisions, and the event says so (``design_state``);
    a later survey's job failing leaves its design as it was;
    removes_design: the caller deletes the design instead (``design_state`` "removed").
    A checks job's revision stands: its checks fail with the reason and a checks event.
    """
    finish_job(job, "failed", reason)
    if job.cause == models.CHECKS_CAUSE:
        revision_checks.store_checks(session, job, None, reason)
        return
    site = session.get_one(models.Site, job.site_id)
    lock_site(session, job.site_id)
    design = session.get(models.Design, job.design_id)
    design_state: Literal["failed", "removed"] | None = None
    if removes_design:
        design_state = "removed"
    elif job.cause == "design" and design is not None and design.last_number == 0:
        design.state = "failed"
        design_state = "failed"
    event = JobFailedEvent(site.name, job.design_id, job.id, reason, design_state)
    add_event(session, job.site_id, event)


def release(job: models.Job) -> None:
    """Give a claimed job back (pending) to be claimed again."""
    job.state = "pending"
    job.lease_owner = None
    job.lease_until = None


class LeaseKeeper:
    """Renews a claim's lease every lease_s / 3 while the compute runs (a context manager)."""

    def __init__(self, db: Database, claim: Claim, *, lease_s: float):
        self._db = db
        self._claim = claim
        self._lease_s = lease_s
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="embank-lease", daemon=True)

    def __enter__(self) -> LeaseKeeper:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=self._lease_s)

    def _run(self) -> None:
        while not self._stop.wait(self._lease_s / 3):
            try:
                with self._db.write() as session:
                    session.execute(
                        update(models.Job)
                        .where(
                            models.Job.id == self._claim.job_id,
                            models.Job.lease_owner == self._claim.owner,
                            models.Job.state == "running",
                        )
                        .values(lease_until=now_utc() + timedelta(seconds=self._lease_s))
                    )
            except Exception as exc:  # the next renewal tries again; the lease may lapse
                log.warning("lease renewal of job %s failed: %s", self._claim.job_id, exc)


def site_unfinished_jobs(session: Session, site_id: int) -> int:
    """The jobs of one site not finished yet (pending or running): its upload backlog."""
    return int(
        session.execute(
            select(func.count(models.Job.id)).where(
                models.Job.site_id == site_id, models.Job.state.in_(UNFINISHED)
            )
        ).scalar_one()
    )


def pending_backlog(session: Session) -> tuple[int, float]:
    """(number of unfinished jobs, age in seconds of the oldest one)."""
    count, oldest = session.execute(
        select(func.count(models.Job.id), func.min(models.Job.created_at)).where(
            models.Job.state.in_(UNFINISHED)
        )
    ).one()
    age = 0.0 if oldest is None else max(0.0, (now_utc() - oldest).total_seconds())
    return int(count), age
