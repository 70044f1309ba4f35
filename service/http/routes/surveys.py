"""Survey uploads (maps and point clouds) and their downloads."""

from __future__ import annotations

import functools
from datetime import datetime
from typing import Literal

from fastapi import APIRouter, Depends, Header, Query, Request, Response
from fastapi.concurrency import run_in_threadpool

from embank.schemas.service import JobPublic, SurveyPublic, SurveySource
from embank.service.auth import Principal
from embank.service.compute.memory import release_free_memory
from embank.service.errors import PayloadTooLarge, UnsupportedMediaType
from embank.service.http.bodies import off_loop
from embank.service.http.context import Context, get_context, get_principal
from embank.service.http.maps_out import (
    MEDIA,
    content_disposition,
    content_of,
    encode_map,
    negotiate,
)
from embank.service.http.routes.params import SiteName, SurveyId
from embank.service.http.views import job_public, survey_public
from embank.service.ingest.maps_in import PartCounter, multipart_file, upload_format
from embank.service.ingest.upload import SurveyUpload, checked_key, handle_upload, taken_at_utc
from embank.service.storage import queries, store

router = APIRouter(prefix="/v1/sites/{site}/surveys", tags=["surveys"])

# Smaller uploads free too little to be worth a trim of their own (the job worker trims once
# their revisions are done, service.pipeline.workers). Its thread-pool round trip is what they would
# wait for: each hop back to the event loop queues behind the wake-ups of the upload's own
# survey event, 300 watchers' in bench/service.py's watchers section.
TRIM_AFTER_BYTES = 1 << 20

UPLOAD_BODY = {
    "required": True,
    "description": "the survey as map JSON, a GeoTIFF, an NPY (heights of the site's frame), "
    "LAS, LAZ or PLY, by its Content-Type, or as one multipart file part; raw bytes sent as "
    "application/octet-stream (as a generated client sends a File) name their format with "
    "?format=",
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
    key = checked_key(idempotency_key)
    content_type = request.headers.get("content-type") or ""
    multipart = content_type.split(";")[0].strip().lower() == "multipart/form-data"
    octets = content_type.split(";")[0].strip().lower() == "application/octet-stream"
    if octets and not format:
        raise UnsupportedMediaType(
            "an application/octet-stream upload needs ?format=json|tif|npy|las|laz|ply"
        )
    fmt = None if multipart else upload_format(None if octets else content_type, format)
    taken = taken_at_utc(taken_at)
    parts = PartCounter(content_type, ctx.settings.max_multipart_parts) if multipart else None
    body = await _read_limited(request, ctx.settings.max_upload_bytes, parts)
    if fmt is None:  # multipart: the file part names it
        one_file = functools.partial(multipart_file, max_parts=ctx.settings.max_multipart_parts)
        body, part_format = await off_loop(request.scope, one_file, body, content_type)
        if part_format is None and not format:
            raise UnsupportedMediaType(
                "the file part names no upload format: give it a Content-Type or a file name "
                "ending .json, .tif, .npy, .las, .laz or .ply, or add ?format="
            )
        fmt = upload_format(None if part_format is None else MEDIA_OF[part_format], format)
    trim_after = len(body) >= TRIM_AFTER_BYTES
    upload = SurveyUpload(
        site,
        body,
        fmt,
        source,
        taken_at=taken,
        replaces_reference=replaces_reference,
        idempotency_key=key,
        role=who.role,
    )
    try:
        uploaded = await run_in_threadpool(handle_upload, ctx.uploads, upload, survey_public)
    finally:
        del body, upload  # the decoded cloud or raster is gone too: give its pages back
        if trim_after:
            await run_in_threadpool(release_free_memory)
    if uploaded.replayed:
        response.status_code = 200
        response.headers["Idempotent-Replayed"] = "true"
    response.headers["Location"] = f"/v1/sites/{site}/surveys/{uploaded.answer.id}"
    return uploaded.answer


async def _read_limited(request: Request, limit: int, parts: PartCounter | None) -> bytes:
    """The body, counted as it streams in (a declared Content-Length is checked in front,
    by service.http.limits); chunked uploads over the limit, and multipart bodies of too
    many parts, stop here."""
    chunks, size = [], 0
    async for chunk in request.stream():
        size += len(chunk)
        if size > limit:
            raise PayloadTooLarge(f"the upload exceeds the limit of {limit:,} bytes")
        if parts is not None:
            parts.add(chunk)
        chunks.append(chunk)
    return b"".join(chunks)


@router.get("", response_model=list[SurveyPublic])
def list_surveys(
    site: SiteName,
    limit: int = Query(default=100, ge=1, le=1000),
    after: int | None = Query(
        default=None,
        ge=0,
        le=2**62,
        description="page from the oldest: surveys with an id above this, oldest first "
        "(without it: the newest `limit` surveys, oldest first)",
    ),
    ctx: Context = Depends(get_context),
    who: Principal = Depends(get_principal),
) -> list[SurveyPublic]:
    who.require("read", site)
    with ctx.db.read() as session:
        row = store.get_site(session, site)
        rows = queries.surveys_of(session, row, limit=limit, after=after)
        return [survey_public(s, row) for s in rows]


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
        return [job_public(job) for job in store.survey_jobs(session, survey)]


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
