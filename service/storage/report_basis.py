"""The reads behind a revision's progress report (service.pipeline.progress_report): its
facts (site, CRS, design, dates, the checks' headline), the pose times of the machines that
build its design up to the revision, and its maps."""

from __future__ import annotations

from sqlalchemy import select
from sqlalchemy.orm import Session

from embank.service.pipeline.progress_report import ReportFacts
from embank.service.storage import models, queries
from embank.service.storage.queries import RevisionMaps, StateCaches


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
        poses=_pose_times(session, design, revision),
    )
    return facts, maps


def _survey(session: Session, survey_id: int | None) -> models.Survey | None:
    return None if survey_id is None else session.get(models.Survey, survey_id)


def _pose_times(
    session: Session, design: models.Design, revision: models.Revision
) -> dict[str, tuple]:
    """{machine name: its pose times up to the revision, in order} of every machine of the
    site that builds the design."""
    machines = session.execute(
        select(models.Machine.id, models.Machine.name).where(models.Machine.design_id == design.id)
    ).all()
    times: dict[str, tuple] = {}
    for machine_id, name in machines:
        rows = session.execute(
            select(models.MachinePose.created_at)
            .where(
                models.MachinePose.machine_id == machine_id,
                models.MachinePose.created_at <= revision.created_at,
            )
            .order_by(models.MachinePose.id)
        ).scalars()
        times[name] = tuple(rows)
    return times
