"""The reads behind a revision's progress report (service.pipeline.progress_report): its
facts (site, CRS, design, dates, the checks' headline), the pose times of the machines that
build its design up to the revision, and its maps."""

from __future__ import annotations

from sqlalchemy import select
from sqlalchemy.orm import Session

from embank.service.pipeline.progress_report import MachineHours, ReportFacts, machine_hours
from embank.service.storage import models, queries
from embank.service.storage.queries import RevisionMaps, StateCaches

POSES_AT_ONCE = 10_000  # rows of poses read at a time


def report_basis(
    session: Session,
    site: models.Site,
    design: models.Design,
    revision: models.Revision,
    caches: StateCaches,
) -> tuple[ReportFacts, RevisionMaps]:
    """(the report's facts, the revision's maps: current after the survey that caused it)."""
    maps = queries.revision_maps(session, site, design, revision, caches)
    if revision.survey_id == design.original_survey_id:
        maps["current"] = maps["original"]  # one state: the same map, not a copy
    survey = _survey(session, revision.survey_id)
    original = _survey(session, design.original_survey_id)
    checks = (revision.volumes or {}).get("checks")
    facts = ReportFacts(
        site=site.name,
        crs=site.crs,
        design_id=design.id,
        design_name=design.name,
        number=revision.number,
        cause=revision.cause,
        made_at=revision.created_at,
        survey_id=revision.survey_id,
        survey_taken_at=survey.taken_at if survey else None,
        original_survey_id=design.original_survey_id,
        original_taken_at=original.taken_at if original else None,
        checks=checks if isinstance(checks, dict) else None,
        machine_hours=_machine_hours(session, design, revision),
    )
    return facts, maps


def _survey(session: Session, survey_id: int | None) -> models.Survey | None:
    return None if survey_id is None else session.get(models.Survey, survey_id)


def _machine_hours(
    session: Session, design: models.Design, revision: models.Revision
) -> tuple[MachineHours, ...]:
    """The hours of every machine that builds the design, from its poses up to the
    revision, streamed in time order (a machine stores about one a second)."""
    machines = session.execute(
        select(models.Machine.id, models.Machine.name)
        .where(models.Machine.design_id == design.id)
        .order_by(models.Machine.name)
    ).all()
    hours = []
    for machine_id, name in machines:
        stamps = session.execute(
            select(models.MachinePose.created_at)
            .where(
                models.MachinePose.machine_id == machine_id,
                models.MachinePose.created_at <= revision.created_at,
            )
            .order_by(models.MachinePose.created_at, models.MachinePose.id)
            .execution_options(yield_per=POSES_AT_ONCE)
        ).scalars()
        hours.append(machine_hours(name, stamps))
    return tuple(hours)
