"""Writes and reads of the service's durable state, each inside the caller's transaction.

An accepted survey, the site's fused state after it (service.pipeline.site_state) and one job per
active design of its site go in together (``add_survey``); a revision goes in with the next
number of its design, under the design's row lock, together with its events
(``insert_revision``).
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import UTC, datetime

import numpy as np
from sqlalchemy import select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from embank.service.errors import Conflict, NotFound
from embank.service.pipeline import revision_checks
from embank.service.pipeline.revision_work import RevisionWork
from embank.service.pipeline.site_state import FusedState, first_state, fuse_survey, taken_of_cells
from embank.service.storage import models
from embank.service.storage.blobs import pack_array, unpack_array
from embank.service.storage.event_payloads import (
    Event,
    ProgressEvent,
    RevisionEvent,
    SurveyEvent,
)
from embank.service.storage.events import JOBS_CHANNEL, add_event, lock_site, notify
from embank.service.storage.map_cache import MapCache
from embank.terrain.elevation_map import ElevationMap
from embank.terrain.frame import MapFrame

PENDING_ID = -1  # the survey id of a fused state prepared before its survey row exists


@dataclass(frozen=True)
class PreparedState:
    """A fused state made before the survey's transaction, on the state after based_on.

    Cells the new survey sets carry PENDING_ID until the row has its id; z_packed is the
    stored blob of the heights (they do not depend on the id), packed outside the lock;
    None when the state's heights are the survey's map bit for bit (a first survey, one that
    set every cell): they are then not stored twice but read back from the survey's blob.
    """

    based_on: int | None
    state: FusedState
    z_packed: tuple[bytes, str] | None  # None: the heights are the survey's own, bit for bit
    taken_at: datetime


def site_frame(site: models.Site) -> MapFrame:
    return MapFrame(
        site.origin_x_m, site.origin_y_m, site.resolution_m, site.rows, site.cols, site.crs
    )


def site_local_origin_m(site: models.Site) -> tuple[float, float, float]:
    """The site's local origin (x, y, z) [m]: the one set, else design.georef's default."""
    from embank.design.georef import local_origin_m

    x, y, z = site.local_origin_x_m, site.local_origin_y_m, site.local_origin_z_m
    stored = None if x is None or y is None or z is None else (x, y, z)
    return local_origin_m(site_frame(site), stored)


def set_site_local_origin(site: models.Site, origin_m: tuple[float, float, float] | None) -> None:
    """Set the site's local origin (x, y, z) [m]; None returns it to the default."""
    x, y, z = (None, None, None) if origin_m is None else origin_m
    site.local_origin_x_m, site.local_origin_y_m, site.local_origin_z_m = x, y, z


def add_site(
    session: Session,
    name: str,
    frame: MapFrame,
    *,
    description: str,
    local_origin_m: tuple[float, float, float] | None = None,
) -> models.Site:
    """A new site on frame (its id assigned); Conflict when the name is taken."""
    site = models.Site(
        name=name,
        origin_x_m=frame.origin_x_m,
        origin_y_m=frame.origin_y_m,
        resolution_m=frame.resolution_m,
        rows=frame.rows,
        cols=frame.cols,
        crs=frame.crs,
        description=description,
    )
    set_site_local_origin(site, local_origin_m)
    session.add(site)
    try:
        session.flush()
    except IntegrityError:
        raise Conflict(f"site {name!r} exists already") from None
    return site


def get_site(session: Session, name: str) -> models.Site:
    site = session.execute(select(models.Site).where(models.Site.name == name)).scalar_one_or_none()
    if site is None:
        raise NotFound(f"site {name!r} does not exist")
    return site


def get_design(
    session: Session, site: models.Site, design_id: int, *, for_update: bool = False
) -> models.Design:
    stmt = select(models.Design).where(
        models.Design.id == design_id, models.Design.site_id == site.id
    )
    if for_update:
        stmt = stmt.with_for_update(key_share=True)
    design = session.execute(stmt).scalar_one_or_none()
    if design is None:
        raise NotFound(f"design {design_id} does not exist on site {site.name!r}")
    return design


def get_revision(session: Session, design: models.Design, number: int) -> models.Revision:
    stmt = select(models.Revision).where(
        models.Revision.design_id == design.id, models.Revision.number == number
    )
    revision = session.execute(stmt).scalar_one_or_none()
    if revision is None:
        raise NotFound(
            f"design {design.id} has no revision {number} (latest is {design.last_number})"
        )
    return revision


def get_survey(session: Session, site: models.Site, survey_id: int) -> models.Survey:
    survey = session.get(models.Survey, survey_id)
    if survey is None or survey.site_id != site.id:
        raise NotFound(f"survey {survey_id} does not exist on site {site.name!r}")
    return survey


def survey_jobs(session: Session, survey: models.Survey) -> list[models.Job]:
    """The revision jobs the survey queued, in order (not the checks that follow them)."""
    stmt = (
        select(models.Job)
        .where(models.Job.survey_id == survey.id, models.Job.cause != models.CHECKS_CAUSE)
        .order_by(models.Job.id)
    )
    return list(session.execute(stmt).scalars())


def keyed_survey(session: Session, site: models.Site, key: str) -> tuple[str, models.Survey] | None:
    """(the request sha256 stored with the Idempotency-Key, its survey); None for a new key."""
    row = session.execute(
        select(models.IdempotencyKey).where(
            models.IdempotencyKey.site_id == site.id, models.IdempotencyKey.key == key
        )
    ).scalar_one_or_none()
    if row is None:
        return None
    return row.request_sha256, get_survey(session, site, row.survey_id)


def latest_survey(session: Session, site_id: int) -> models.Survey | None:
    stmt = (
        select(models.Survey)
        .where(models.Survey.site_id == site_id)
        .order_by(models.Survey.id.desc())
    )
    return session.execute(stmt.limit(1)).scalar_one_or_none()


def survey_map(
    survey: models.Survey, frame: MapFrame, cache: MapCache | None = None
) -> ElevationMap:
    """The survey's map; from the cache of committed maps when given, else the checked blob."""
    if cache is not None and (hit := cache.get(survey.id)) is not None and hit.frame == frame:
        return hit
    elevation = ElevationMap(
        frame, unpack_array(survey.z_zlib, survey.z_sha256, "<f4", frame.shape)
    )
    if cache is not None:
        cache.put(survey.id, elevation)
    return elevation


def desired_map(revision: models.Revision, frame: MapFrame) -> ElevationMap:
    return ElevationMap(
        frame, unpack_array(revision.desired_zlib, revision.desired_sha256, "<f4", frame.shape)
    )


def part_array(revision: models.Revision, frame: MapFrame) -> np.ndarray:
    return unpack_array(revision.part_zlib, revision.part_sha256, "u1", frame.shape)


def design_line_xy(revision: models.Revision) -> np.ndarray:
    """The revision's design line, shape (N, 2) [m]."""
    return np.asarray(revision.design_line, dtype=float).reshape(-1, 2)


def taken_s(moment: datetime) -> float:
    """Seconds since the epoch of an aware moment (UtcDateTime reads every stored one so)."""
    return moment.timestamp()


def survey_state(
    session: Session,
    survey: models.Survey,
    frame: MapFrame,
    cache: MapCache | None = None,
    survey_cache: MapCache | None = None,
) -> FusedState:
    """The site's fused state after survey (a survey stored before migration 0003: itself)."""
    hit = None if cache is None else cache.get(survey.id)
    if hit is not None and hit.elevation.frame == frame:
        return hit
    elevation = _fused_heights(survey, frame, survey_cache)
    if survey.provenance_zlib is None:  # stored before migration 0003: the survey alone
        state = first_state(elevation, survey.id, taken_s(survey.taken_at))
    else:
        ids = unpack_array(
            survey.provenance_zlib, survey.provenance_sha256 or "", "<i4", frame.shape
        )
        present = [int(i) for i in np.unique(ids) if i != 0]
        rows = session.execute(
            select(models.Survey.id, models.Survey.taken_at).where(models.Survey.id.in_(present))
        ).all()
        taken = taken_of_cells(ids, {int(i): taken_s(t) for i, t in rows})
        state = FusedState(elevation, ids, taken)
    if cache is not None:
        cache.put(survey.id, state)
    return state


def state_map(
    survey: models.Survey,
    frame: MapFrame,
    states: MapCache | None = None,
    heights: MapCache | None = None,
) -> ElevationMap:
    """The fused heights of the site after survey: what designs re-balance against.

    From the cached state when `states` holds it; else only the heights are read (and kept
    in `heights`): the per-cell provenance costs as much to unpack and is not needed here.
    """
    state = None if states is None else states.get(survey.id)
    if state is not None and state.elevation.frame == frame:
        return state.elevation
    hit = None if heights is None else heights.get(survey.id)
    if hit is not None and hit.frame == frame:
        return hit
    elevation = _fused_heights(survey, frame)
    if heights is not None:
        heights.put(survey.id, elevation)
    return elevation


def _fused_heights(
    survey: models.Survey, frame: MapFrame, survey_cache: MapCache | None = None
) -> ElevationMap:
    """The fused heights stored after survey; the survey's own map where no state was stored
    (its state's heights were its own, or it is from before migration 0003)."""
    if survey.provenance_zlib is None or survey.state_zlib is None:
        return survey_map(survey, frame, survey_cache)
    z = unpack_array(survey.state_zlib, survey.state_sha256 or "", "<f4", frame.shape)
    return ElevationMap(frame, z)


def current_state(
    session: Session, site: models.Site, cache: MapCache | None = None
) -> tuple[models.Survey | None, FusedState | None]:
    """(the site's latest survey, the fused state after it); (None, None) without surveys."""
    latest = latest_survey(session, site.id)
    if latest is None:
        return None, None
    return latest, survey_state(session, latest, site_frame(site), cache)


def prepare_state(
    based_on: int | None,
    previous: FusedState | None,
    elevation: ElevationMap,
    taken_at: datetime,
    *,
    replaces_reference: bool,
) -> PreparedState:
    """The fused state after a survey not yet stored (its cells carry PENDING_ID)."""
    when = taken_s(taken_at)
    if previous is None or replaces_reference:
        state = first_state(elevation, PENDING_ID, when)
    else:
        state = fuse_survey(previous, elevation, PENDING_ID, when)
    z = state.elevation.z_m
    own = _same_bits(z, elevation.z_m)  # e.g. a first survey, or one that set every cell
    return PreparedState(based_on, state, None if own else pack_array(z, "<f4"), taken_at)


def _same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether two height arrays store as the same float32 bytes (NaNs included)."""
    return np.asarray(a, "<f4").tobytes() == np.asarray(b, "<f4").tobytes()


def add_survey(
    session: Session,
    site: models.Site,
    elevation: ElevationMap,
    *,
    source: str,
    taken_at: datetime | None,
    input_format: str,
    reprojected_from: str | None,
    replaces_reference: bool = False,
    prepared: PreparedState | None = None,
    overlap=None,
    state_cache: MapCache | None = None,
) -> tuple[models.Survey, list[int]]:
    """Insert a survey, the site's fused state after it and one pending job per active design.

    The site lock is taken first, so survey and job ids of a site are assigned in commit
    order and a design's revisions follow its surveys in the order they were accepted. A
    prepared state made on another survey than the site's latest is made again here.
    taken_at None: the survey is taken when accepted (the time under the site lock), so
    surveys without a time fuse in the order they are accepted. A survey that replaces the
    reference restarts the state from itself alone and becomes the original terrain of every
    active design.
    """
    z_zlib, z_sha = pack_array(elevation.z_m, "<f4")
    lock_site(session, site.id)
    latest, previous = current_state(session, site, state_cache)
    based_on = None if latest is None else latest.id
    if taken_at is None:
        taken_at = datetime.now(UTC)
        if prepared is not None and not _same_fusion(previous, prepared.taken_at, taken_at):
            prepared = None
    elif prepared is not None and prepared.taken_at != taken_at:
        prepared = None
    if prepared is None or prepared.based_on != based_on:
        prepared = prepare_state(
            based_on, previous, elevation, taken_at, replaces_reference=replaces_reference
        )
    survey = models.Survey(
        site_id=site.id,
        source=source,
        taken_at=taken_at,
        input_format=input_format,
        reprojected_from=reprojected_from,
        valid_share=elevation.valid_share,
        z_zlib=z_zlib,
        z_sha256=z_sha,
        replaces_reference=replaces_reference,
        overlap_share=None if overlap is None else overlap.overlap_share,
        median_abs_dz_m=None if overlap is None else overlap.median_abs_dz_m,
    )
    session.add(survey)
    session.flush()
    ids = np.where(prepared.state.survey_id == PENDING_ID, survey.id, prepared.state.survey_id)
    if prepared.z_packed is None:  # the state is this survey's map: its blob serves both
        survey.state_zlib, survey.state_sha256 = None, z_sha
    else:
        survey.state_zlib, survey.state_sha256 = prepared.z_packed
    survey.provenance_zlib, survey.provenance_sha256 = pack_array(ids, "<i4")
    designs = list(
        session.execute(
            select(models.Design).where(
                models.Design.site_id == site.id, models.Design.state == "active"
            )
        ).scalars()
    )
    if replaces_reference:
        for design in designs:
            design.original_survey_id = survey.id
    jobs = [models.Job(site_id=site.id, design_id=d.id, survey_id=survey.id) for d in designs]
    session.add_all(jobs)
    session.flush()
    add_event(session, site.id, SurveyEvent(site=site.name, survey_id=survey.id, source=source))
    if jobs:
        notify(session, JOBS_CHANNEL, str(survey.id))
    if state_cache is not None:
        taken = np.where(ids == survey.id, taken_s(taken_at), prepared.state.taken_s)
        state = FusedState(prepared.state.elevation, ids.astype(np.int32), taken)
        state_cache.put_after_commit(session, survey.id, state)
    return survey, [j.id for j in jobs]


def _same_fusion(previous: FusedState | None, prepared_at: datetime, accepted_at: datetime) -> bool:
    """A state prepared at prepared_at fuses as one at accepted_at: no cell's time between."""
    if previous is None:
        return True
    lo, hi = sorted((taken_s(prepared_at), taken_s(accepted_at)))
    return not bool(np.any((previous.taken_s > lo) & (previous.taken_s <= hi)))


def rename_design(design: models.Design, *, name: str | None, state: str | None) -> None:
    """Give the design a new name or state (None: keep it); written at the flush."""
    if state is not None:
        design.state = state
    if name is not None:
        design.name = name


def record_event(session: Session, site: models.Site, event: Event) -> None:
    """An event of the site in the caller's transaction (a spec change, ...)."""
    add_event(session, site.id, event)


def lock_design(session: Session, design_id: int) -> models.Design:
    """The design row, locked for the rest of the transaction (its number is assigned)."""
    return session.execute(
        select(models.Design).where(models.Design.id == design_id).with_for_update(key_share=True)
    ).scalar_one()


def insert_revision(
    session: Session,
    site: models.Site,
    design: models.Design,
    work: RevisionWork,
    *,
    cause: str,
    survey: models.Survey,
    checks_follow: bool,
) -> models.Revision:
    """Insert a revision's work (service.pipeline.revision_work) with the design's next number (the
    design row is locked); checks_follow: with the job that makes its design checks
    (service.pipeline.revision_checks), its summary saying they are pending."""
    result, progress = work.result, work.progress
    d_zlib, d_sha = work.desired_packed
    p_zlib, p_sha = work.part_packed
    number = design.last_number + 1
    revision = models.Revision(
        design_id=design.id,
        number=number,
        cause=cause,
        survey_id=survey.id,
        desired_zlib=d_zlib,
        desired_sha256=d_sha,
        part_zlib=p_zlib,
        part_sha256=p_sha,
        design_line=revision_checks.stored_line(result.design_line_xy),
        volumes=json_ready(_volumes_document(work, checks_follow=checks_follow)),
        free_parameter=str(result.free_parameter),
        free_value=float(result.free_value),
        balanced=bool(result.balanced),
        imbalance_m3=float(result.imbalance_m3),
        mean_error_m=progress.mean_error_m,
        p95_abs_error_m=progress.p95_abs_error_m,
        mean_error_by_part_m=dict(progress.mean_error_by_part_m),
        moved_share=progress.moved_share,
        spec=design.spec,
    )
    session.add(revision)
    design.last_number = number
    if checks_follow:
        session.add(
            models.Job(
                site_id=site.id,
                design_id=design.id,
                survey_id=survey.id,
                cause=models.CHECKS_CAUSE,
                number=number,
            )
        )
    session.flush()
    lock_site(session, site.id)
    add_event(
        session,
        site.id,
        RevisionEvent(
            site=site.name,
            design_id=design.id,
            number=number,
            survey_id=survey.id,
            balanced=revision.balanced,
            cause=cause,
        ),
    )
    add_event(
        session,
        site.id,
        ProgressEvent(
            site=site.name,
            design_id=design.id,
            number=number,
            survey_id=survey.id,
            moved_share=progress.moved_share,
            mean_error_m=progress.mean_error_m,
            mean_error_by_part_m=dict(progress.mean_error_by_part_m),
            p95_abs_error_m=progress.p95_abs_error_m,
        ),
    )
    return revision


def json_ready(value):
    """Plain JSON types from numpy scalars and arrays (NaN/inf become None)."""
    if isinstance(value, dict):
        return {str(k): json_ready(v) for k, v in value.items()}
    if isinstance(value, list | tuple | np.ndarray):
        return [json_ready(v) for v in (value.tolist() if isinstance(value, np.ndarray) else value)]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value


def _volumes_document(work: RevisionWork, *, checks_follow: bool) -> dict:
    """The stored volumes JSON: the revision's Volumes and the headline of its checks,
    pending when they follow (service.pipeline.revision_checks), else the counts the
    engine gave, if any."""
    result = work.result
    doc = result.volumes.as_dict()
    if checks_follow:
        doc["checks"] = dict(revision_checks.PENDING)
    elif result.checks is not None:
        doc["checks"] = dict(result.checks)
    return doc
