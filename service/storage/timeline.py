"""The reads behind a site's timeline (GET /v1/sites/{site}/timeline): its survey, revision,
spec and checks events from the event log (service.storage.events), each survey event with
its row's facts (when it was taken, its share of the site, the machine that sent it).

The event log is the one dated record of all four: spec changes and finished checks are
kept nowhere else with their time, and an undone request's rows leave with their events
(service.pipeline.undo), so the log never names a revision that is gone.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime

from sqlalchemy import select
from sqlalchemy.orm import Session

from embank.service.storage import models

TIMELINE_KINDS = ("survey", "revision", "spec", "checks")


@dataclass(frozen=True)
class SurveyFacts:
    """What a survey's row adds to its event."""

    taken_at: datetime
    valid_share: float
    machine: str | None  # the machine that sent it over ROS


@dataclass(frozen=True)
class TimelineEvent:
    """One event of a timeline kind, as stored."""

    event_id: int
    kind: str
    at: datetime
    payload: dict
    survey: SurveyFacts | None  # survey events only; None when the row is gone


def timeline_events(
    session: Session, site: models.Site, *, after: int, limit: int
) -> list[TimelineEvent]:
    """The site's first `limit` events of TIMELINE_KINDS with an id above `after`, in order."""
    rows = session.execute(
        select(models.Event.id, models.Event.kind, models.Event.created_at, models.Event.payload)
        .where(
            models.Event.site_id == site.id,
            models.Event.id > after,
            models.Event.kind.in_(TIMELINE_KINDS),
        )
        .order_by(models.Event.id)
        .limit(limit)
    ).all()
    ids = [
        int(r.payload["survey_id"])
        for r in rows
        if r.kind == "survey" and isinstance(r.payload.get("survey_id"), int)
    ]
    facts = _survey_facts(session, ids)
    return [
        TimelineEvent(
            r.id,
            r.kind,
            r.created_at,
            r.payload,
            facts.get(r.payload.get("survey_id")) if r.kind == "survey" else None,
        )
        for r in rows
    ]


def _survey_facts(session: Session, ids: list[int]) -> dict[int, SurveyFacts]:
    if not ids:
        return {}
    rows = session.execute(
        select(
            models.Survey.id,
            models.Survey.taken_at,
            models.Survey.valid_share,
            models.Machine.name,
        )
        .outerjoin(models.MachineSurvey, models.MachineSurvey.survey_id == models.Survey.id)
        .outerjoin(models.Machine, models.Machine.id == models.MachineSurvey.machine_id)
        .where(models.Survey.id.in_(ids))
    ).all()
    return {int(r[0]): SurveyFacts(r[1], float(r[2]), r[3]) for r in rows}
