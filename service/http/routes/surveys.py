"""Survey uploads (maps and point clouds) and their downloads."""

from __future__ import annotations

import hashlib
from datetime import UTC, datetime
from typing import Literal

from fastapi import APIRouter, Depends, Header, Query, Request, Response
from fastapi.concurrency import run_in_threadpool
from sqlalchemy import select
from sqlalchemy.exc import IntegrityError

from embank.schemas.service import JobPublic, SurveyPublic, SurveySource
from embank.service.auth import Principal
from embank.service.compute.memory import release_free_memory
from embank.service.errors import PayloadTooLarge, Unprocessable, UnsupportedMediaType
from embank.service.http.context import Context, get_context, get_principal
from embank.service.http.limits import upload_limits
from embank.service.http.maps_out import (
    MEDIA,
    content_disposition,
    content_of,
    encode_map,
    negotiate,
)
from embank.service.http.routes.params import SiteName, SurveyId
from embank.service.http.views import survey_public
from embank.service.ingest.maps_in import multipart_file, upload_format
from embank.service.storage import models, store

router = APIRouter(prefix="/v1/sites/{site}/surveys", tags=["surveys"])

# Smaller uploads free too little to be worth a trim of their own (the job worker trims once
# their revisions are done, service.pipeline.workers). Its thread-pool round trip is what they would
# wait for: each hop back to the event loop queues behind the wake-ups of the upload's own
# survey event, 300 watchers' in bench/service.py's watchers section.
TRIM_AFTER_BYTES = 1 << 20

UPLOAD_BODY = {
    "required": True,
    "content": {
        media: {"schema": {"$ref": "#/components/schemas/MapPayload"}}
        if media == "application/json"
        else {"schema": {"type": "string", "format": "binary"}}
        for media in (
            "application/json",
            "image/tiff",
            "application/x-npy",
            "application/vnd.las",
            "application/vnd.laszip",
            "application/x-ply",
            "application/octet-stream",
        )
    }
    | {
        "multipart/form-data": {
            "schema": {
                "type": "object",
                "properties": {"file": {"type": "string", "format": "binary"}},
                "required": ["file"],
            }
        }
    },
}
MEDIA_OF = {"json": "application/json", "tif": "image/tiff", "npy": "application/x-npy"} | {
    "las": "application/vnd.las",
    "laz": "application/vnd.laszip",
    "ply": "application/x-ply",
}


@router.post(
    "",
    status_code=201,
    response_model=SurveyPublic,
    openapi_extra={"requestBody": UPLOAD_BODY},
    responses={
        200: {
            "model": SurveyPublic,
            "description": "a replay of an earlier upload with the same Idempotency-Key",
        }
    },
)
async def post_survey(
    site: SiteName,
    request: Request,
    response: Response,
    source: SurveySource = "manual",
    taken_at: datetime | None = None,
    format: Literal["json", "tif", "tiff", "npy", "las", "laz", "ply"] | None = Query(
        default=None, description="overrides the Content-Type"
    ),
    replaces_reference: bool = Query(
        default=False,
        description="the survey is the site's new reference: no plausibility check against "
        "the state, which restarts from it, and every active design is rebuilt on it",
    ),
    idempotency_key: str | None = Header(default=None, max_length=200),
    ctx: Context = Depends(get_context),
    who: Principal = Depends(get_principal),
) -> SurveyPublic:
    """Upload a survey; every active design of the site gets a new revision from it."""
    who.require("upload_survey", site)
    if idempotency_key is not None and not (
        idempotency_key.isascii() and idempotency_key.isprintable()
    ):
        raise Unprocessable("Idempotency-Key must be printable ASCII")
    content_type = request.headers.get("content-type") or ""
    multipart = content_type.split(";")[0].strip().lower() == "multipart/form-data"
    octets = content_type.split(";")[0].strip().lower() == "application/octet-stream"
    if octets and not format:
        raise UnsupportedMediaType(
            "an application/octet-stream upload needs ?format=json|tif|npy|las|laz|ply"
        )
    fmt = None if multipart else upload_format(None if octets else content_type, format)
    given_taken_at = _sane_taken_at(taken_at)
    body = await _read_limited(request, ctx.settings.max_upload_bytes)
    if multipart:
        body, part_format = multipart_file(body, content_type)
        if part_format is None and not format:
            raise UnsupportedMediaType(
                "the file part names no upload format: give it a Content-Type or a file name "
                "ending .json, .tif, .npy, .las, .laz or .ply, or add ?format="
            )
        fmt = upload_format(MEDIA_OF.get(part_format), format)
    trim_after = len(body) >= TRIM_AFTER_BYTES
    try:
        survey, replayed = await run_in_threadpool(
            _accept,
            ctx,
            site,
            body,
            fmt,
            source=source,
            taken_at=given_taken_at,
            key=idempotency_key,
            replaces_reference=replaces_reference,
            role=who.role,
        )
    finally:
        del body  # the decoded cloud or raster is gone too: give its pages back
        if trim_after:
            await run_in_threadpool(release_free_memory)
    if replayed:
        response.status_code = 200
        response.headers["Idempotent-Replayed"] = "true"
    response.headers["Location"] = f"/v1/sites/{site}/surveys/{survey.id}"
    return survey


TAKEN_AT_RANGE = (datetime(1970, 1, 1, tzinfo=UTC), datetime(2200, 1, 1, tzinfo=UTC))


def _sane_taken_at(taken_at: datetime | None) -> datetime | None:
    """taken_at in UTC (SQLite keeps no offset, so a local time would read back shifted),
    422 outside 1970..2200 (checked on the wall time first: 9999-12-31T23:59:59-14:00
    overflows when converted)."""
    if taken_at is None:
        return None
    low, high = TAKEN_AT_RANGE
    if not low.year <= taken_at.year < high.year:
        raise Unprocessable(
            f"taken_at {taken_at.isoformat()} is outside {low.date()} .. {high.date()}"
        )
    taken = taken_at.replace(tzinfo=UTC) if taken_at.tzinfo is None else taken_at.astimezone(UTC)
    if not low <= taken < high:
        raise Unprocessable(
            f"taken_at {taken_at.isoformat()} is outside {low.date()} .. {high.date()}"
        )
    return taken


async def _read_limited(request: Request, limit: int) -> bytes:
    """The body, counted as it streams in (a declared Content-Length is checked in front,
    by service.http.limits); chunked uploads over the limit stop here."""
    chunks, size = [], 0
    async for chunk in request.stream():
        size += len(chunk)
        if size > limit:
            raise PayloadTooLarge(f"the upload exceeds the limit of {limit:,} bytes")
        chunks.append(chunk)
    return b"".join(chunks)


def _accept(
    ctx: Context,
    site_name: str,
    body: bytes,
    fmt: str,
    *,
    source,
    taken_at,
    key,
    replaces_reference: bool,
    role: str = "admin",
) -> tuple[SurveyPublic, bool]:
    request_hash = None
    if key is not None:  # what a retry must repeat to be the same upload
        parts = [fmt.encode(), source.encode(), str(replaces_reference).encode(), body]
        if taken_at is not None:  # absent: the hash of keys stored before it counted
            parts.append(taken_at.isoformat().encode())
        request_hash = hashlib.sha256(b"|".join(parts)).hexdigest()
    with ctx.db.read() as session:
        site = store.get_site(session, site_name)
        frame = store.site_frame(site)
        if key is not None:
            replay = _replay(session, site, key, request_hash)
            if replay is not None:
                return replay, True
    decoded = ctx.decoder.decode(
        body,
        fmt,
        frame,
        limits=upload_limits(ctx.settings, role),
        timeout_s=ctx.settings.decode_timeout_s,
        stopping=lambda: ctx.hub.closing,
    )
    try:
        accepted = ctx.pipeline.accept_survey(
            site_name,
            decoded.elevation,
            source=source,
            taken_at=taken_at,
            input_format=decoded.input_format,
            reprojected_from=decoded.reprojected_from,
            replaces_reference=replaces_reference,
            idempotency=None if key is None else (key, request_hash),
            present=survey_public,
        )
        return accepted.answer, False
    except IntegrityError:
        if key is None:
            raise
    with ctx.db.read() as session:  # a concurrent upload with the same key won
        replay = _replay(session, site, key, request_hash)
        if replay is None:
            raise Unprocessable(f"Idempotency-Key {key!r} could not be stored")
        return replay, True


def _replay(session, site: models.Site, key: str, request_hash: str) -> SurveyPublic | None:
    row = session.execute(
        select(models.IdempotencyKey).where(
            models.IdempotencyKey.site_id == site.id, models.IdempotencyKey.key == key
        )
    ).scalar_one_or_none()
    if row is None:
        return None
    if row.request_sha256 != request_hash:
        raise Unprocessable(
            f"Idempotency-Key {key!r} was used before for a different upload "
            "(its format, source, taken_at or bytes differ)"
        )
    survey = session.get(models.Survey, row.survey_id)
    jobs = session.execute(
        select(models.Job.id).where(models.Job.survey_id == survey.id).order_by(models.Job.id)
    ).scalars()
    return survey_public(survey, site, list(jobs))


@router.get("", response_model=list[SurveyPublic])
def list_surveys(
    site: SiteName,
    limit: int = Query(default=100, ge=1, le=1000),
    ctx: Context = Depends(get_context),
    who: Principal = Depends(get_principal),
) -> list[SurveyPublic]:
    who.require("read", site)
    with ctx.db.read() as session:
        row = store.get_site(session, site)
        stmt = (
            select(models.Survey)
            .where(models.Survey.site_id == row.id)
            .order_by(models.Survey.id.desc())
            .limit(limit)
        )
        return [survey_public(s, row) for s in reversed(list(session.execute(stmt).scalars()))]


@router.get("/{survey_id}", response_model=SurveyPublic)
def get_survey(
    site: SiteName,
    survey_id: SurveyId,
    ctx: Context = Depends(get_context),
    who: Principal = Depends(get_principal),
) -> SurveyPublic:
    who.require("read", site)
    with ctx.db.read() as session:
        row = store.get_site(session, site)
        return survey_public(store.get_survey(session, row, survey_id), row)


@router.get("/{survey_id}/jobs", response_model=list[JobPublic])
def get_survey_jobs(
    site: SiteName,
    survey_id: SurveyId,
    ctx: Context = Depends(get_context),
    who: Principal = Depends(get_principal),
) -> list[JobPublic]:
    """The revision jobs this survey queued: pending, done, or failed with the reason."""
    who.require("read", site)
    with ctx.db.read() as session:
        survey = store.get_survey(session, store.get_site(session, site), survey_id)
        jobs = session.execute(
            select(models.Job).where(models.Job.survey_id == survey.id).order_by(models.Job.id)
        )
        return [
            JobPublic(
                id=j.id,
                design_id=j.design_id,
                survey_id=j.survey_id,
                state=j.state,
                error=j.error,
                cause=j.cause,
                attempts=j.attempts,
            )
            for j in jobs.scalars()
        ]


@router.get(
    "/{survey_id}/map",
    response_class=Response,
    responses={200: {"content": content_of(("json", "tif", "npy"))}},
)
def get_survey_map(
    site: SiteName,
    survey_id: SurveyId,
    request: Request,
    format: Literal["json", "tif", "tiff", "npy"] | None = None,
    ctx: Context = Depends(get_context),
    who: Principal = Depends(get_principal),
) -> Response:
    """The survey's map on the site grid, as JSON, GeoTIFF or NPY."""
    who.require("read", site)
    fmt = negotiate(format, request.headers.get("accept"), ("json", "tif", "npy"))
    with ctx.db.read() as session:
        row = store.get_site(session, site)
        elevation = store.survey_map(
            store.get_survey(session, row, survey_id), store.site_frame(row)
        )
    return Response(
        encode_map(elevation, fmt),
        media_type=MEDIA[fmt],
        headers={"Content-Disposition": content_disposition(f"{site}-survey{survey_id}", fmt)},
    )
