"""The revision pipeline: every revision of every design is made here, by one path.

Use cases (called by the routes, the job workers and the ROS link alike)::

    accept_survey  a survey (drone, excavator window, manual)  -> plausibility (heights:
                   terrain.plausibility; overlap and datum: the state) -> fused state
                   + one job per active design, in one transaction
    create_design  a design + its revision-1 job (claimed by the request), then revise
                   (a failure after the first commit removes the design: service.pipeline.undo)
    accept_spec    a new spec for a design as a job carrying the spec, then revise, then
                   the request's other changes (a failure undoes the change: service.pipeline.undo)
    run_next       a worker: claim the next job (lease committed), then revise or check
    revise         a claimed job: read its inputs, compute OUTSIDE any write transaction
                   (the lease renewed meanwhile), store the revision with its events and
                   the job of its checks if the job is still held and its number still the
                   next, publish (the machine gets the map now)
    check          a claimed checks job: the design checks of the stored revision, made
                   from its row and kept with it, announced by a checks event
                   (service.pipeline.revision_checks)

A design is built on its original terrain (the site's fused state after its first survey)
and re-balanced against the fused state after each later survey (service.pipeline.site_state).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from functools import partial
from typing import TYPE_CHECKING, Generic, Literal, TypeVar, overload

import numpy as np
from sqlalchemy import delete, select
from sqlalchemy.orm import Session

from embank.service.errors import DOMAIN_ERRORS, DesignRejected, SurveyImplausible
from embank.service.metrics import Metrics
from embank.service.pipeline import jobs, revision_checks, undo
from embank.service.pipeline.engine import CheckReport, ComputeStopped, DesignEngine
from embank.service.pipeline.revision_work import RevisionWork, revision_work
from embank.service.pipeline.site_state import Overlap, overlap_of
from embank.service.settings import Settings
from embank.service.storage import models, queries, store
from embank.service.storage.db import Database
from embank.service.storage.event_payloads import SurveyFailedEvent
from embank.service.storage.events import add_event, lock_site
from embank.service.watch.hub import EventHub
from embank.terrain import plausibility
from embank.terrain.elevation_map import ElevationMap

if TYPE_CHECKING:
    from embank.design.result import RevisionResult
    from embank.design.spec_fields import SpecDocument

log = logging.getLogger("embank.service.pipeline.revisions")
# (site name, revision number, RevisionResult, current state, design id) after the commit
RevisionSubscriber = Callable[[str, int, "RevisionResult", ElevationMap, int], None]
Answer = TypeVar("Answer", covariant=True)  # what a request makes of a stored change
Made = TypeVar("Made")


@dataclass(frozen=True)
class SurveyIntake:
    """Where a survey comes from and how, as accept_survey stores it with the map.

    taken_at None: taken when accepted (fused in the order surveys are accepted);
    idempotency: (key, request sha256) stored with it; machine_id: the machine
    (service/ros/machines.py) whose map this is, recorded with it.
    """

    source: str
    input_format: str
    taken_at: datetime | None = None
    reprojected_from: str | None = None
    replaces_reference: bool = False
    idempotency: tuple[str, str] | None = None
    machine_id: int | None = None


@dataclass(frozen=True)
class AcceptedSurvey(Generic[Answer]):
    survey: models.Survey
    site: models.Site
    job_ids: list[int]
    answer: Answer  # what accept_survey's present() made (None without one)


OutcomeKind = Literal[
    "revised", "checked", "queued", "refused", "failed", "lost", "retry", "skipped", "stopped"
]


@dataclass(frozen=True)
class Outcome:
    """How a claimed job ended: 'revised' (with number), 'checked' (a checks job: its
    revision's checks are kept, done or failed), 'queued' (accept_spec: left to the
    workers), 'refused' (with reason), 'failed', 'lost', 'retry', 'skipped', 'stopped' (the
    service stopped during the compute; given back)."""

    kind: OutcomeKind
    reason: str | None = None
    number: int | None = None


@dataclass(frozen=True)
class _Inputs:
    site_name: str
    site_id: int
    design_id: int
    cause: str
    spec: SpecDocument
    original: ElevationMap
    current: ElevationMap
    sets_original: bool
    last_number: int
    archived: bool


class RevisionPipeline:
    """The use cases above on one database, engine and event hub (built by create_app)."""

    def __init__(
        self,
        db: Database,
        engine: DesignEngine,
        hub: EventHub,
        settings: Settings,
        metrics: Metrics | None = None,
    ):
        self.db = db
        self.engine = engine
        self.hub = hub
        self.settings = settings
        self.metrics = metrics
        self._subscribers: list[RevisionSubscriber] = []

    def subscribe(self, callback: RevisionSubscriber) -> None:
        """callback(site name, number, RevisionResult, current map) after each committed revision."""
        self._subscribers.append(callback)

    @property
    def subscribers(self) -> tuple[RevisionSubscriber, ...]:
        return tuple(self._subscribers)

    # --- surveys ----------------------------------------------------------------------
    @overload
    def accept_survey(
        self, site_name: str, elevation: ElevationMap, intake: SurveyIntake, present: None = None
    ) -> AcceptedSurvey[None]: ...

    @overload
    def accept_survey(
        self,
        site_name: str,
        elevation: ElevationMap,
        intake: SurveyIntake,
        present: Callable[[models.Survey, models.Site, list[int]], Made],
    ) -> AcceptedSurvey[Made]: ...

    def accept_survey(
        self,
        site_name: str,
        elevation: ElevationMap,
        intake: SurveyIntake,
        present: Callable[[models.Survey, models.Site, list[int]], Made] | None = None,
    ) -> AcceptedSurvey[Made | None]:
        """Check a survey on the site's grid against the site's state, fuse it and queue its jobs.

        intake: where the survey comes from and how (SurveyIntake).
        Raises SurveyImplausible (422) naming the rule and its figure, after recording a
        survey_failed event, when its heights are implausible (terrain.plausibility: beyond
        the site's bounds, a spike, or too few known cells for a reference) or its known cells
        lie a datum-like offset from the state or overlap it too little (unless
        intake.replaces_reference). present(survey, site, job ids): the request's answer, made before the commit (so a
        failure making it stores nothing), returned as AcceptedSurvey.answer.
        """
        taken = None if intake.taken_at is None else models.as_utc(intake.taken_at)
        with self.db.read() as session:
            site = store.get_site(session, site_name)
            latest, previous = store.current_state(session, site, self.db.states)
        state_z_m = None if previous is None else previous.elevation.z_m
        overlap = None if state_z_m is None else overlap_of(state_z_m, elevation.z_m)
        self._check_plausible(
            site,
            elevation.z_m,
            None if intake.replaces_reference else state_z_m,
            overlap,
            intake.source,
        )
        prepared = store.prepare_state(
            None if latest is None else latest.id,
            previous,
            elevation,
            taken or datetime.now(UTC),
            replaces_reference=intake.replaces_reference,
        )
        with self.db.write() as session:
            survey, job_ids = store.add_survey(
                session,
                site,
                elevation,
                source=intake.source,
                taken_at=taken,
                input_format=intake.input_format,
                reprojected_from=intake.reprojected_from,
                replaces_reference=intake.replaces_reference,
                prepared=prepared,
                overlap=overlap,
                state_cache=self.db.states,
            )
            if intake.idempotency is not None:
                key, request_sha256 = intake.idempotency
                session.add(
                    models.IdempotencyKey(
                        site_id=site.id,
                        key=key,
                        request_sha256=request_sha256,
                        survey_id=survey.id,
                    )
                )
                session.flush()
            if intake.machine_id is not None:
                session.add(models.MachineSurvey(survey_id=survey.id, machine_id=intake.machine_id))
            answer = None if present is None else present(survey, site, job_ids)
        # committed: remember the map, wake the workers and readers; none of it may fail
        # the request now (its survey is stored)
        after_commit(
            lambda: self.db.survey_maps.put(survey.id, elevation), self.hub.poke_jobs, self.hub.poke
        )
        return AcceptedSurvey(survey, site, job_ids, answer)

    def _check_plausible(
        self,
        site: models.Site,
        survey_z_m: np.ndarray,
        state_z_m: np.ndarray | None,
        overlap: Overlap | None,
        source: str,
    ) -> None:
        """Refuse a survey that, fused onto a state (state_z_m; None for a first survey or a
        new reference), overlaps it too little or lies at a datum-like offset from it, or
        whose heights break a rule of terrain.plausibility: a survey_failed event, then
        SurveyImplausible naming the rule and its figure."""
        reason = None
        if state_z_m is not None and overlap is not None:  # a datum offset says so first
            reason = self._overlap_refusal(overlap)
        if reason is None:
            refusal = plausibility.survey_refusal(
                survey_z_m,
                state_z_m,
                margin_m=_height_margin_m(site, self.settings),
                spike_floor_m=self.settings.spike_limit_m,
                min_reference_share=self.settings.min_overlap_share,
            )
            reason = None if refusal is None else str(refusal)
        if reason is None:
            return
        with self.db.write() as session:
            lock_site(session, site.id)
            failed = SurveyFailedEvent(
                site.name,
                source,
                reason,
                None if overlap is None else overlap.overlap_share,
                None if overlap is None else overlap.median_abs_dz_m,
            )
            add_event(session, site.id, failed)
        self.hub.poke()
        raise SurveyImplausible(reason)

    def _overlap_refusal(self, overlap: Overlap) -> str | None:
        """Why a survey overlaps the state too little or lies a datum-like offset from it."""
        limit_m = self.settings.max_datum_offset_m
        min_share = self.settings.min_overlap_share
        if overlap.overlap_share < min_share:
            return (
                f"the survey overlaps the site's known state by {overlap.overlap_share:.1%} of its "
                f"{overlap.survey_cells:,} known cells, below the minimum of {min_share:.1%}"
            )
        if overlap.median_abs_dz_m is not None and overlap.median_abs_dz_m > limit_m:
            return (
                f"the survey's median |dz| against the site's state is {overlap.median_abs_dz_m:.3f} m "
                f"over {overlap.overlap_cells:,} overlapping cells, beyond {limit_m:g} m: a datum "
                "offset? Upload with replaces_reference=true if it is the new reference"
            )
        return None

    # --- designs and specs ------------------------------------------------------------
    def create_design(
        self,
        site_name: str,
        name: str,
        spec: SpecDocument,
        *,
        present: Callable[[Session, models.Design], Made],
    ) -> Made:
        """A new design; with a survey on the site its revision 1 is made through the job path.

        Returns present(session, design), made in a read after the last commit. Raises
        DesignRejected when the spec is invalid or revision 1 cannot be made or balanced;
        the design is then not kept. Any other failure after the design
        was committed removes it again (service.pipeline.undo) before it propagates.
        """
        self._parse(spec)
        owner = jobs.new_owner("design")
        with self.db.write() as session:
            site = store.get_site(session, site_name)
            lock_site(session, site.id)
            basis = store.latest_survey(session, site.id)
            design = models.Design(site_id=site.id, name=name, spec=spec, state="active")
            design.original_survey_id = None if basis is None else basis.id
            session.add(design)
            session.flush()
            job = None
            if basis is not None:
                job = models.Job(
                    site_id=site.id, design_id=design.id, survey_id=basis.id, cause="design"
                )
                jobs.claim_new(session, job, owner, lease_s=self.settings.job_lease_s)
                session.add(job)
                session.flush()
            design_id = design.id
        try:
            if job is not None:
                outcome = self.revise(jobs.Claim(job.id, owner, 1))
                if outcome.kind == "refused":
                    raise DesignRejected(outcome.reason or "the design cannot be made")
            with self.db.read() as session:
                answer = present(session, session.get_one(models.Design, design_id))
        except DesignRejected:
            raise
        except Exception:
            undo.remove_new_design(self.db, design_id)
            raise
        after_commit(self.hub.poke, self.hub.poke_jobs)
        return answer

    def accept_spec(
        self,
        site_name: str,
        design_id: int,
        spec: SpecDocument,
        *,
        finish: Callable[[Session, models.Site, models.Design], None] | None = None,
    ) -> Outcome:
        """A new spec for a design: a job carrying it; the design takes the spec with the
        revision it makes (a refused spec leaves the design as it was).

        finish(session, site, design): the request's other changes (name, state, the spec
        event), in a write transaction once the spec is taken or queued (not when refused).
        Returns the outcome: 'revised' with the number, 'queued' when the site has no survey
        yet (the spec then taken at once) or an older job of the design runs, 'refused'. Any
        failure after the job was committed undoes the change (service.pipeline.undo) before it
        propagates.
        """
        self._parse(spec)
        owner = jobs.new_owner("spec")
        with self.db.write() as session:
            site = store.get_site(session, site_name)
            design = store.get_design(session, site, design_id, for_update=True)
            lock_site(session, site.id)
            basis = store.latest_survey(session, site.id)
            if basis is None or design.original_survey_id is None:
                design.spec = spec
                if finish is not None:
                    finish(session, site, design)
                return Outcome("queued")
            old_spec = design.spec
            job = models.Job(
                site_id=site.id, design_id=design.id, survey_id=basis.id, cause="spec", spec=spec
            )
            # claimed as it is inserted (as create_design's revision 1), unless an older job of
            # the design is unfinished: a worker would otherwise take it before this request
            older = session.execute(
                select(models.Job.id).where(
                    models.Job.design_id == design.id,
                    models.Job.state.in_(jobs.UNFINISHED),
                    models.Job.cause != models.CHECKS_CAUSE,
                )
            ).first()
            if older is None:
                jobs.claim_new(session, job, owner, lease_s=self.settings.job_lease_s)
            session.add(job)
            session.flush()
            job_id = job.id
            claim = None if older is not None else jobs.Claim(job.id, owner, job.attempts)
        outcome = None
        try:
            outcome = Outcome("queued") if claim is None else self.revise(claim)
            if outcome.kind == "refused":
                return outcome
            if finish is not None:
                with self.db.write() as session:
                    site = store.get_site(session, site_name)
                    lock_site(session, site.id)
                    finish(session, site, store.get_design(session, site, design_id))
        except Exception:
            number = outcome.number if outcome is not None else None
            undo.undo_spec_change(self.db, design_id, job_id, old_spec=old_spec, number=number)
            raise
        if claim is None:  # the workers take the job in turn
            after_commit(self.hub.poke_jobs)
        return outcome

    def _parse(self, spec: SpecDocument) -> None:
        try:
            self.engine.parse(spec)
        except DOMAIN_ERRORS as exc:
            raise DesignRejected(f"spec: {exc}") from None

    # --- the job path -----------------------------------------------------------------
    def run_next(self, owner: str, *, queue: jobs.Queue | None = None) -> bool:
        """Claim and revise (or check) one job (a worker's step); False when none is due.
        queue: only revision jobs, or only checks jobs (service.pipeline.workers)."""
        with self.db.write() as session:
            claim = jobs.claim_next(
                session,
                owner,
                lease_s=self.settings.job_lease_s,
                max_attempts=self.settings.max_job_attempts,
                queue=queue,
            )
        if claim is None:
            return False
        if claim.cause == models.CHECKS_CAUSE:
            self.check(claim)
        else:
            self.revise(claim)
        return True

    def revise(self, claim: jobs.Claim) -> Outcome:
        """Make, store and publish the revision of a claimed job (see the module docstring)."""
        started = time.perf_counter()
        try:
            inputs = self._inputs(claim)
            if inputs is None:
                return Outcome("lost")
            if inputs.archived:
                return self._end(claim, "done", "skipped: the design is archived", kind="skipped")
            with jobs.LeaseKeeper(self.db, claim, lease_s=self.settings.job_lease_s):
                try:
                    work = revision_work(self.engine, inputs.spec, inputs.original, inputs.current)
                except DOMAIN_ERRORS as exc:
                    return self._refuse(claim, inputs, _cannot_make(inputs.cause, exc))
                result = work.result
                if inputs.cause == "design" and not result.balanced:
                    return self._refuse(claim, inputs, _cannot_balance(result))
            outcome = self._store(claim, inputs, work)
        except ComputeStopped as exc:
            return self._stopped(claim, exc)
        except Exception as exc:
            log.exception("job %s failed unexpectedly", claim.job_id)
            return self._unexpected(claim, exc)
        if outcome.kind == "revised" and outcome.number is not None:
            self._published(inputs, outcome.number, result, time.perf_counter() - started)
        return outcome

    def _inputs(self, claim: jobs.Claim) -> _Inputs | None:
        with self.db.read() as session:
            job = session.get(models.Job, claim.job_id)
            if job is None or job.state != "running" or job.lease_owner != claim.owner:
                return None
            design = session.get_one(models.Design, job.design_id)
            site = session.get_one(models.Site, job.site_id)
            frame = store.site_frame(site)
            survey = session.get_one(models.Survey, job.survey_id)
            current = store.state_map(survey, frame, *self.db.state_caches())
            sets_original = design.original_survey_id is None
            if sets_original or design.original_survey_id == survey.id:
                original = current
            else:
                base = session.get_one(models.Survey, design.original_survey_id)
                original = store.state_map(base, frame, *self.db.state_caches())
            return _Inputs(
                site.name,
                site.id,
                design.id,
                job.cause,
                job.spec if job.spec is not None else design.spec,
                original,
                current,
                sets_original,
                design.last_number,
                design.state != "active",
            )

    def _store(self, claim: jobs.Claim, inputs: _Inputs, work: RevisionWork) -> Outcome:
        with self.db.write() as session:
            job = jobs.held_job(session, claim)
            if job is None:
                return Outcome("lost")  # the lease lapsed and another worker took the job
            design = store.lock_design(session, inputs.design_id)
            if design.last_number != inputs.last_number:
                jobs.release(job)  # another revision came in between: compute again
                return Outcome("retry")
            if inputs.sets_original:
                design.original_survey_id = job.survey_id
            if job.spec is not None:
                design.spec = job.spec
            site = session.get_one(models.Site, inputs.site_id)
            survey = session.get_one(models.Survey, job.survey_id)
            revision = store.insert_revision(
                session,
                site,
                design,
                work,
                cause=inputs.cause,
                survey=survey,
                checks_follow=revision_checks.makes_checks(self.engine),
            )
            jobs.finish_job(job, "done", None)
            lag_s = (jobs.now_utc() - job.created_at).total_seconds()
            number = revision.number
        if self.metrics is not None:
            self.metrics.revisions.inc()
            self.metrics.job_lag.observe(max(lag_s, 0.0))
        log.info("revision %s of design %s (%s)", number, inputs.design_id, inputs.cause)
        return Outcome("revised", number=number)

    def _published(
        self, inputs: _Inputs, number: int, result: RevisionResult, seconds: float
    ) -> None:
        """Wake readers and hand the revision on (a failing hand-off, ROS, must not touch
        the finished job); it is already durable."""
        steps: list[Callable[[], object]] = [self.hub.poke, self.hub.poke_jobs]
        if self.metrics is not None:
            steps.append(partial(self.metrics.job_seconds.observe, seconds))
        for callback in self._subscribers:
            steps.append(
                partial(
                    callback, inputs.site_name, number, result, inputs.current, inputs.design_id
                )
            )
        after_commit(*steps)

    def check(self, claim: jobs.Claim) -> Outcome:
        """Make and keep the design checks of a claimed checks job's revision (see the module
        docstring); a failure of the checks is kept as their outcome, the revision stands."""
        try:
            with self.db.read() as session:
                basis = self._checks_basis(session, claim)
            if basis is None:
                return Outcome("lost")
            if isinstance(basis, queries.ChecksInputs):
                with jobs.LeaseKeeper(self.db, claim, lease_s=self.settings.job_lease_s):
                    report, error = revision_checks.attempt(
                        self.engine, basis.spec, **basis.maps, **basis.free
                    )
            else:  # kept already (the checks route made them first)
                report, error = basis, None
            with self.db.write() as session:
                job = jobs.held_job(session, claim)
                if job is None:
                    return Outcome("lost")
                revision_checks.store_checks(session, job, report, error)
                jobs.finish_job(job, "done", None)
        except ComputeStopped as exc:
            return self._stopped(claim, exc)
        except Exception as exc:
            log.exception("checks job %s failed unexpectedly", claim.job_id)
            return self._unexpected(claim, exc)
        after_commit(self.hub.poke)
        return Outcome("checked", error)

    def _checks_basis(
        self, session: Session, claim: jobs.Claim
    ) -> queries.ChecksInputs | CheckReport | None:
        """What the checks job's revision is checked from, its kept report, or None when
        the job is no longer held; a revision gone (its request undone) is an empty report."""
        job = session.get(models.Job, claim.job_id)
        if job is None or job.state != "running" or job.lease_owner != claim.owner:
            return None
        revision = revision_checks.checked_revision(session, job)
        if revision is None:
            return {}
        design = session.get_one(models.Design, job.design_id)
        site = session.get_one(models.Site, job.site_id)
        caches = self.db.state_caches()
        return queries.checks_basis(session, site, design, revision, caches, kept=True)

    def _refuse(self, claim: jobs.Claim, inputs: _Inputs, reason: str) -> Outcome:
        """The design cannot be made: the job fails (a new design is not kept)."""
        with self.db.write() as session:
            job = jobs.held_job(session, claim)
            if job is None:
                return Outcome("lost")
            jobs.fail_job(session, job, reason, removes_design=inputs.cause == "design")
            if inputs.cause == "design":
                session.flush()
                session.execute(delete(models.Job).where(models.Job.design_id == inputs.design_id))
                session.execute(delete(models.Design).where(models.Design.id == inputs.design_id))
        after_commit(self.hub.poke)
        return Outcome("refused", reason)

    def _end(
        self, claim: jobs.Claim, state: jobs.EndState, reason: str | None, *, kind: OutcomeKind
    ) -> Outcome:
        with self.db.write() as session:
            job = jobs.held_job(session, claim)
            if job is None:
                return Outcome("lost")
            jobs.finish_job(job, state, reason)
        return Outcome(kind, reason)

    def _stopped(self, claim: jobs.Claim, exc: ComputeStopped) -> Outcome:
        """The service is stopping: give the job back, its attempt not counted."""
        if not self._give_back(claim, fail_reason=None):
            return Outcome("lost")
        return Outcome("stopped", str(exc))

    def _unexpected(self, claim: jobs.Claim, exc: Exception) -> Outcome:
        """A bug or a lost database: retry until the job has used its attempts."""
        reason = f"internal error: {type(exc).__name__}: {exc}"
        if not self._give_back(claim, fail_reason=reason):
            return Outcome("lost")
        return Outcome("failed", reason)

    def _give_back(self, claim: jobs.Claim, *, fail_reason: str | None) -> bool:
        """Release a held job to be claimed again (False when it is no longer held); with
        fail_reason the attempt counts and a job out of attempts fails with it, without it
        the attempt is not counted."""
        try:
            with self.db.write() as session:
                job = jobs.held_job(session, claim)
                if job is None:
                    return False
                if fail_reason is None:
                    jobs.release(job)
                    job.attempts -= 1
                elif job.attempts >= self.settings.max_job_attempts:
                    jobs.fail_job(session, job, fail_reason)
                else:
                    jobs.release(job)
        except Exception:
            log.exception("job %s could not be given back; its lease will lapse", claim.job_id)
        return True


def after_commit(*steps: Callable[[], object]) -> None:
    """Run what follows a commit (cache fills, wake-ups): a failure is logged, never raised,
    so a request whose change is committed is never answered with a 500."""
    for step in steps:
        try:
            step()
        except Exception:
            log.exception("a step after the commit failed; the change is stored")


def _height_margin_m(site: models.Site, settings: Settings) -> float:
    """The site's own height margin, else the service's (terrain.plausibility.height_bounds_m)."""
    return settings.height_margin_m if site.height_margin_m is None else site.height_margin_m


def _cannot_make(cause: str, exc: Exception) -> str:
    if cause == "design":
        return f"the design cannot be made on the latest survey: {exc}"
    return f"the design cannot be recomputed: {exc}"


def _cannot_balance(result: RevisionResult) -> str:
    return (
        "the design cannot balance cut and fill on the latest survey: "
        f"{result.imbalance_m3:+.3f} m3 left with {result.free_parameter} = {result.free_value:.3f}"
    )
