"""The design checks of a revision (design/checks.py): a step of their own after it.

A revision is stored, announced and handed to the machine first; its checks follow as a job
of cause ``checks`` (models.CHECKS_CAUSE) inserted with it, so a crash between the two
steps loses neither: the job's lease lapses and a worker makes the checks again. Until
then the summary says ``{"state": "pending"}``; once made, the report is kept in the row and
the summary carries its headline with ``state`` "done", or "failed" with the reason, and a
``checks`` event announces them (event_payloads.ChecksEvent).

The report is made from the revision's row (float32 heights, the part layer, the design
line as the row keeps it), so the report made by the job and one made later from the row
(the checks route, for rows from before migration 0006) are the same, bit for bit. The
headline carries whether the swale stopped draining after the revision before
(``stops_draining``, design.checks.headline); the checks of a design run in the order of
its revisions (service.pipeline.jobs), so the one before is known.

The checks are advisory: a failure in them is written into the headline and never costs
the revision.
"""

from __future__ import annotations

import json
from typing import TYPE_CHECKING, Any

import numpy as np
from sqlalchemy import select, update
from sqlalchemy.orm import Session

from embank.service.pipeline.engine import CheckReport, ComputeStopped, DesignEngine
from embank.service.storage import models
from embank.service.storage.event_payloads import ChecksEvent, ChecksState
from embank.service.storage.events import add_event, lock_site

if TYPE_CHECKING:
    from embank.design.spec_fields import SpecDocument

PENDING: dict[str, Any] = {"state": "pending"}  # the headline of checks still to be made


def stored_line(design_line_xy: np.ndarray) -> list[list[float]]:
    """The design line as a revision row keeps it: [x, y] vertices rounded to 0.1 mm."""
    return np.asarray(design_line_xy, dtype=float).reshape(-1, 2).round(4).tolist()


def makes_checks(engine: DesignEngine) -> bool:
    """Whether the engine makes check reports (an engine of compute processes says so for
    the engine its children run)."""
    return bool(getattr(engine, "makes_checks", hasattr(engine, "check_report")))


def report_of(
    engine: DesignEngine, spec_doc: SpecDocument, **revision: object
) -> CheckReport | None:
    """The engine's check report of a stored revision (desired, part, design_line_xy,
    original, current, free_parameter, free_value); None when the engine makes none."""
    make = getattr(engine, "check_report", None)
    return None if make is None else make(spec_doc, **revision)


def attempt(
    engine: DesignEngine, spec_doc: SpecDocument, **revision: object
) -> tuple[CheckReport | None, str | None]:
    """(report, None), or (None, the error) when the checks fail; a stopping service
    (ComputeStopped) is no failure of theirs and propagates."""
    try:
        return report_of(engine, spec_doc, **revision), None
    except ComputeStopped:
        raise
    except Exception as exc:  # noqa: BLE001  (advisory: see the module docstring)
        return None, f"{type(exc).__name__}: {exc}"


def storable(report: CheckReport | None) -> CheckReport | None:
    """The report if a JSON column takes it as it is (PostgreSQL's JSON refuses NaN), else None."""
    if report is None:
        return None
    try:
        json.dumps(report, allow_nan=False)
    except ValueError:
        return None
    return report


def previous_drains(session: Session, design_id: int, number: int) -> bool | None:
    """Whether the swale of revision number - 1 drains (None for the first, or unknown)."""
    if number <= 1:
        return None
    volumes = session.execute(
        select(models.Revision.volumes).where(
            models.Revision.design_id == design_id, models.Revision.number == number - 1
        )
    ).scalar_one_or_none()
    return ((volumes or {}).get("checks") or {}).get("drains")


def headline(
    report: CheckReport | None, error: str | None, previous: bool | None
) -> dict[str, Any] | None:
    """What the revision summary carries of its checks (schemas.service.RevisionChecksPublic):
    design.checks.headline and state "done", or the error and state "failed"."""
    from embank.design.checks import headline as design_headline

    if report is None:
        return None if error is None else {"state": "failed", "error": error}
    return {"state": "done", **design_headline(report, previous)}


def keep_report(session: Session, revision_id: int, report: CheckReport) -> None:
    """Store the report of a revision stored without one (the first writer wins)."""
    if storable(report) is None:
        return
    session.execute(
        update(models.Revision)
        .where(models.Revision.id == revision_id, models.Revision.checks.is_(None))
        .values(checks=report)
    )


def checked_revision(session: Session, job: models.Job) -> models.Revision | None:
    """The revision a checks job checks; None when it is gone (its request was undone)."""
    return session.execute(
        select(models.Revision).where(
            models.Revision.design_id == job.design_id, models.Revision.number == job.number
        )
    ).scalar_one_or_none()


def store_checks(
    session: Session, job: models.Job, report: CheckReport | None, error: str | None
) -> None:
    """Keep the checks of the job's revision (report, or the error they failed with) and
    announce them with a checks event; nothing when the revision is gone."""
    revision = checked_revision(session, job)
    if revision is None or job.number is None:
        return
    if error is None and report is None:
        error = "the engine made no report"
    if report is not None:
        keep_report(session, revision.id, report)
    previous = previous_drains(session, job.design_id, job.number)
    revision.volumes = {**revision.volumes, "checks": headline(report, error, previous)}
    site = session.get_one(models.Site, job.site_id)
    lock_site(session, site.id)
    state: ChecksState = "done" if error is None else "failed"
    add_event(session, site.id, ChecksEvent(site.name, job.design_id, job.number, state, error))
