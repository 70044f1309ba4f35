"""The reads behind the HTTP answers (service.http.routes).

Each gives what one answer needs: rows for service.http.views to present, or plain values
(numbers, maps, frozen dataclasses) where a route decides on a row's fields. The SQL of the
routes lives here and in service.storage.store; no route reads a row's columns itself.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime
from typing import Any

import numpy as np
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from embank.service.errors import NotFound
from embank.service.pipeline.engine import CheckReport
from embank.service.pipeline.site_state import NEVER_KNOWN, FusedState
from embank.service.storage import models, store
from embank.service.storage.events import events_after
from embank.service.storage.map_cache import MapCache
from embank.terrain.elevation_map import ElevationMap
from embank.terrain.frame import MapFrame

StateCaches = tuple[MapCache, MapCache]  # Database.state_caches(): (states, state heights)
RevisionMaps = dict[str, Any]  # desired, part, design_line_xy, current, original


# --- sites and surveys ----------------------------------------------------------------
def sites_with_surveys(session: Session) -> list[tuple[models.Site, int, int | None]]:
    """Every site, oldest first, with its number of surveys and its latest survey's id."""
    stats: dict[int, tuple[int, int | None]] = {
        site_id: (count, latest)
        for site_id, count, latest in session.execute(
            select(
                models.Survey.site_id, func.count(models.Survey.id), func.max(models.Survey.id)
            ).group_by(models.Survey.site_id)
        ).tuples()
    }
    sites = session.execute(select(models.Site).order_by(models.Site.id)).scalars()
    return [(site, *stats.get(site.id, (0, None))) for site in sites]


def survey_stats(session: Session, site: models.Site) -> tuple[int, int | None]:
    """(the site's number of surveys, its latest survey's id or None)."""
    count, latest = session.execute(
        select(func.count(models.Survey.id), func.max(models.Survey.id)).where(
            models.Survey.site_id == site.id
        )
    ).one()
    return int(count), None if latest is None else int(latest)


def surveys_of(
    session: Session, site: models.Site, *, limit: int, after: int | None = None
) -> list[models.Survey]:
    """The site's newest `limit` surveys, or with `after` its first `limit` surveys of an id
    above it (a page); oldest first either way."""
    stmt = select(models.Survey).where(models.Survey.site_id == site.id)
    if after is not None:
        stmt = stmt.where(models.Survey.id > after).order_by(models.Survey.id).limit(limit)
        return list(session.execute(stmt).scalars().all())
    stmt = stmt.order_by(models.Survey.id.desc()).limit(limit)
    return list(reversed(session.execute(stmt).scalars().all()))


@dataclass(frozen=True)
class SiteState:
    """The site's fused state after its latest survey, with the surveys that set its cells."""

    site_name: str
    frame: MapFrame
    latest_survey_id: int
    state: FusedState
    surveys: list[models.Survey]  # by id


def site_state(session: Session, site_name: str, cache: MapCache | None) -> SiteState:
    """NotFound when the site has no survey yet."""
    site = store.get_site(session, site_name)
    latest, state = store.current_state(session, site, cache)
    if latest is None or state is None:
        raise NotFound(f"site {site_name!r} has no survey yet, so no state")
    ids = [int(i) for i in np.unique(state.survey_id) if i != NEVER_KNOWN]
    surveys = session.execute(
        select(models.Survey).where(models.Survey.id.in_(ids)).order_by(models.Survey.id)
    ).scalars()
    return SiteState(site.name, store.site_frame(site), latest.id, state, list(surveys))


def event_rows(session: Session, site_id: int, after: int) -> list[tuple[int, str, dict]]:
    """(id, kind, payload) of the site's events after id `after`, in order."""
    return [(e.id, e.kind, e.payload) for e in events_after(session, site_id, after)]


# --- designs ----------------------------------------------------------------------------
@dataclass(frozen=True)
class DesignFacts:
    """What a route decides on about a design."""

    id: int
    state: str
    spec: dict


def design_facts(design: models.Design) -> DesignFacts:
    return DesignFacts(design.id, design.state, design.spec)


def designs_of(session: Session, site: models.Site, *, state: str | None) -> list[models.Design]:
    """The site's designs in the given state (every one for None), oldest first."""
    stmt = select(models.Design).where(models.Design.site_id == site.id).order_by(models.Design.id)
    if state is not None:
        stmt = stmt.where(models.Design.state == state)
    return list(session.execute(stmt).scalars())


def building_started(session: Session, design: models.Design) -> bool:
    """A revision from a survey after the original one: the machine has been at work."""
    stmt = select(models.Revision.id).where(
        models.Revision.design_id == design.id,
        models.Revision.survey_id != design.original_survey_id,
    )
    return session.execute(stmt.limit(1)).first() is not None


# --- revisions --------------------------------------------------------------------------
def last_number(session: Session, site_name: str, design_id: int) -> int:
    """The design's newest revision number (0: none yet); NotFound for another site's design."""
    row = session.execute(
        select(models.Design.last_number)
        .join(models.Site, models.Site.id == models.Design.site_id)
        .where(models.Design.id == design_id, models.Site.name == site_name)
    ).first()
    if row is None:  # the right 404: no such site, or no such design on it
        store.get_design(session, store.get_site(session, site_name), design_id)
        raise NotFound(f"design {design_id} does not exist on site {site_name!r}")
    return int(row.last_number)


def latest_mark(session: Session, site_name: str, design_id: int) -> tuple[int, str | None]:
    """The design's newest revision number (0: none yet) and the state of its checks
    ("pending", "done", "failed"; None when it has none); NotFound as last_number."""
    number = last_number(session, site_name, design_id)
    if number == 0:
        return 0, None
    volumes = session.execute(
        select(models.Revision.volumes).where(
            models.Revision.design_id == design_id, models.Revision.number == number
        )
    ).scalar_one()
    checks = (volumes or {}).get("checks")
    return number, checks.get("state") if isinstance(checks, dict) else None


def latest_revision(session: Session, design: models.Design) -> models.Revision:
    """The design's newest revision; NotFound before its first."""
    if design.last_number == 0:
        raise NotFound(f"design {design.id} has no revision yet")
    return store.get_revision(session, design, design.last_number)


def revision_spec(session: Session, site_name: str, design_id: int, number: int) -> dict:
    """The spec the revision was computed with; NotFound for one stored before specs were kept."""
    design = store.get_design(session, store.get_site(session, site_name), design_id)
    revision = store.get_revision(session, design, number)
    if revision.spec is None:
        raise NotFound(f"revision {number} was stored before revisions kept their spec")
    return revision.spec


@dataclass(frozen=True)
class ExportBasis:
    """What names a revision's exports (service.http.export_cache) and dates them."""

    frame: MapFrame
    desired_sha256: str
    part_sha256: str
    design_line: list
    created_at: datetime


def export_basis(site: models.Site, revision: models.Revision) -> ExportBasis:
    return ExportBasis(
        store.site_frame(site),
        revision.desired_sha256,
        revision.part_sha256,
        revision.design_line,
        revision.created_at,
    )


def revision_maps(
    session: Session,
    site: models.Site,
    design: models.Design,
    revision: models.Revision,
    caches: StateCaches,
    *,
    current: models.Survey | None = None,
) -> RevisionMaps:
    """desired, part, design line, current and original maps for pictures, checks, progress.

    current and original are the site's fused states after the survey `current` (default:
    the one that caused the revision) and after the design's original survey
    (service.pipeline.site_state).
    """
    frame = store.site_frame(site)
    if current is None:
        current = _survey(session, revision.survey_id)
    original = None
    if design.original_survey_id is not None:
        original = session.get(models.Survey, design.original_survey_id)
    return {
        "desired": store.desired_map(revision, frame),
        "part": store.part_array(revision, frame),
        "design_line_xy": store.design_line_xy(revision),
        "current": store.state_map(current, frame, *caches),
        "original": store.state_map(original or current, frame, *caches),
    }


def latest_maps(
    session: Session, site: models.Site, design: models.Design, caches: StateCaches
) -> tuple[int, int, RevisionMaps]:
    """(revision number, survey id, maps) of the design's newest revision against the
    site's latest survey."""
    revision = latest_revision(session, design)
    survey = store.latest_survey(session, site.id)
    if survey is None:
        raise NotFound(f"site {site.name!r} has no survey")
    maps = revision_maps(session, site, design, revision, caches, current=survey)
    return revision.number, survey.id, maps


@dataclass(frozen=True)
class ChecksInputs:
    """What a revision's design checks are made from (service.pipeline.revision_checks)."""

    revision_id: int
    spec: dict
    maps: RevisionMaps  # current is original for the revision made on the original survey
    free: dict[str, Any]  # free_parameter, free_value


def checks_basis(
    session: Session,
    site: models.Site,
    design: models.Design,
    revision: models.Revision,
    caches: StateCaches,
    *,
    kept: bool,
) -> CheckReport | ChecksInputs:
    """The design checks' report kept with the revision when `kept` asks for it and there is
    one, else what to make them from."""
    if kept and revision.checks is not None:
        return revision.checks
    maps = revision_maps(session, site, design, revision, caches)
    if revision.survey_id == design.original_survey_id:
        maps["current"] = maps["original"]
    return ChecksInputs(
        revision.id,
        revision.spec if revision.spec is not None else design.spec,
        maps,
        {"free_parameter": revision.free_parameter, "free_value": revision.free_value},
    )


# --- previews ---------------------------------------------------------------------------
@dataclass(frozen=True)
class PreviewBasis:
    """What a design is previewed on: the design's spec and the site's fused states."""

    spec: dict | None  # the design's; None without a design
    original: ElevationMap
    current: ElevationMap
    survey_id: int


def preview_basis(
    session: Session,
    site_name: str,
    design_id: int | None,
    survey_id: int | None,
    caches: StateCaches,
) -> PreviewBasis:
    """The current state is the one after survey survey_id (default the site's latest); the
    original is the one after the design's first survey (without a design: the current)."""
    site = store.get_site(session, site_name)
    design = None if design_id is None else store.get_design(session, site, design_id)
    frame = store.site_frame(site)
    if survey_id is None:
        survey = store.latest_survey(session, site.id)
        if survey is None:
            raise NotFound(f"site {site_name!r} has no survey to compute the design on")
    else:
        survey = store.get_survey(session, site, survey_id)
    current = original = store.state_map(survey, frame, *caches)
    if design is not None and design.original_survey_id not in (None, survey.id):
        first = _survey(session, design.original_survey_id)
        original = store.state_map(first, frame, *caches)
    spec = None if design is None else design.spec
    return PreviewBasis(spec, original, current, survey.id)


def _survey(session: Session, survey_id: int | None) -> models.Survey:
    survey = None if survey_id is None else session.get(models.Survey, survey_id)
    if survey is None:
        raise NotFound(f"survey {survey_id} does not exist")
    return survey
