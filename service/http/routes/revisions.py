"""Revisions: list with long-poll, latest with ETag/304, one revision, desired map, part layer,
design line, pictures, progress."""

from __future__ import annotations

import functools
import json
from typing import Literal

from fastapi import APIRouter, Depends, Header, Query, Request, Response
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import StreamingResponse

from embank.design.exports import ORIGIN_FORMATS, mesh_origin_m, offset_json
from embank.design.georef import offset_text
from embank.schemas.service import (
    MAX_NUMBER,
    DesignLinePublic,
    ErrorsByPartPublic,
    ProgressPublic,
    RevisionPublic,
)
from embank.service.auth import Principal
from embank.service.errors import BadRequest, NotAcceptable, NotFound
from embank.service.http.context import Context, get_context, get_principal
from embank.service.http.export_budget import (
    Deadline,
    check_cost,
    child_memory_bytes,
    export_cost,
)
from embank.service.http.export_cache import chunks
from embank.service.http.export_child import exporter
from embank.service.http.file_twins import file_content
from embank.service.http.maps_out import (
    DESIRED_FORMATS,
    MAP_FORMATS,
    MEDIA,
    PART_FORMATS,
    content_disposition,
    content_of,
    desired_content,
    encode_map,
    encode_parts,
    negotiate,
)
from embank.service.http.routes.params import DesignId, RevisionNumber, SiteName
from embank.service.http.views import design_line_public, etag_of, revision_public
from embank.service.pipeline import revision_checks
from embank.service.pipeline.engine import CheckReport
from embank.service.pipeline.progress import error_map_m, progress_of
from embank.service.storage import queries, store
from embank.service.storage.queries import ChecksInputs, RevisionMaps
from embank.service.watch import long_poll
from embank.service.watch.access import StreamAccess
from embank.service.watch.long_poll import MAX_LIMIT, MAX_LONG_POLL_S
from embank.terrain.elevation_map import ElevationMap
from embank.terrain.frame import MapFrame

router = APIRouter(prefix="/v1/sites/{site}/designs/{design_id}", tags=["revisions"])


@router.get("/revisions", response_model=list[RevisionPublic])
async def list_revisions(
    site: SiteName,
    design_id: DesignId,
    request: Request,
    after: int = Query(
        default=0, ge=0, le=MAX_NUMBER, description="only revisions with a number above this"
    ),
    timeout: float = Query(
        default=0.0, ge=0.0, le=MAX_LONG_POLL_S, description="long-poll: wait up to this many s"
    ),
    limit: int = Query(default=100, ge=1, le=MAX_LIMIT),
    ctx: Context = Depends(get_context),
    who: Principal = Depends(get_principal),
) -> Response:
    """Revisions after number N; with timeout > 0 waits until one exists (long-poll)."""
    # answered by service.watch.long_poll; most re-requests by service.watch.long_poll_path before the router
    who.require("read", site)
    access = StreamAccess(ctx, request.headers.get("authorization"), site)  # ends at a revoke
    body = await long_poll.revisions_json(
        ctx, site, design_id, after=after, limit=limit, timeout_s=timeout, access=access
    )
    if timeout > 0:
        ctx.metrics.long_poll_answers.labels("app").inc()
    return Response(body, media_type="application/json")


@router.get(
    "/revisions/latest",
    response_model=RevisionPublic,
    responses={304: {"description": "unchanged since the ETag in If-None-Match"}},
)
async def latest_revision(
    site: SiteName,
    design_id: DesignId,
    if_none_match: str | None = Header(default=None),
    ctx: Context = Depends(get_context),
    who: Principal = Depends(get_principal),
):
    """The newest revision; 304 when If-None-Match holds its ETag."""
    who.require("read", site)
    known = ctx.latest_etag.get(site, design_id)
    if known is None:
        version = ctx.hub.version
        known = await run_in_threadpool(_latest_mark, ctx, site, design_id)
        ctx.latest_etag.put(site, design_id, known, read_at_version=version)
    number, etag = known
    if number == 0:
        raise NotFound(f"design {design_id} has no revision yet")
    if if_none_match and (
        if_none_match.strip() == "*" or etag in [t.strip() for t in if_none_match.split(",")]
    ):
        return Response(status_code=304, headers={"ETag": etag})
    public = await run_in_threadpool(_revision_summary, ctx, site, design_id, number)
    return Response(
        public.model_dump_json(), media_type="application/json", headers={"ETag": public.etag}
    )


def _latest_mark(ctx: Context, site: str, design_id: int) -> tuple[int, str]:
    """The design's last revision number and that revision's ETag ((0, "") before one)."""
    with ctx.db.read() as session:
        number, checks_state = queries.latest_mark(session, site, design_id)
    return number, etag_of(design_id, number, checks_state) if number else ""


def _revision_summary(ctx: Context, site: str, design_id: int, number: int) -> RevisionPublic:
    with ctx.db.read() as session:
        design = store.get_design(session, store.get_site(session, site), design_id)
        return revision_public(store.get_revision(session, design, number))


@router.get("/revisions/{number}", response_model=RevisionPublic)
def get_revision(
    site: SiteName,
    design_id: DesignId,
    number: RevisionNumber,
    ctx: Context = Depends(get_context),
    who: Principal = Depends(get_principal),
) -> RevisionPublic:
    who.require("read", site)
    with ctx.db.read() as session:
        design = store.get_design(session, store.get_site(session, site), design_id)
        return revision_public(store.get_revision(session, design, number))


@router.get(
    "/revisions/{number}/desired",
    response_class=Response,
    responses={200: {"content": desired_content()}},
)
def get_desired(
    site: SiteName,
    design_id: DesignId,
    number: RevisionNumber,
    request: Request,
    format: Literal[
        "json", "tif", "tiff", "npy", "landxml", "obj", "stl", "glb", "ply", "3dm", "compas", "png"
    ]
    | None = None,
    coordinates: Literal["local", "absolute"] | None = Query(
        None,
        description="obj and ply: absolute site coordinates (obj's default) or local ones "
        "around the site's local origin (the other meshes' only kind)",
    ),
    ctx: Context = Depends(get_context),
    who: Principal = Depends(get_principal),
) -> Response:
    """The desired map of a revision: map JSON, GeoTIFF, NPY, LandXML, a mesh (OBJ, STL, GLB,
    PLY, Rhino .3dm, COMPAS JSON) or a PNG height picture (hillshade with a height legend;
    the cut/fill picture is under /pictures/cutfill)."""
    who.require("read", site)
    fmt = negotiate(format, request.headers.get("accept"), DESIRED_FORMATS)
    if coordinates is not None and fmt not in ("obj", "ply", "stl", "glb"):
        raise BadRequest(f"coordinates applies to the obj, ply, stl and glb formats, not {fmt}")
    if coordinates == "absolute" and fmt in ("stl", "glb"):
        raise BadRequest(f"coordinates=absolute: {fmt} holds float32 vertices, only local ones")
    how = "" if coordinates is None else f"-{coordinates}"
    origin = _local_origin_m(ctx, site) if fmt in ORIGIN_FORMATS else None
    if origin is not None:  # a setting of the site: the ETag names it, caches ask each time
        how += f"-{offset_text(origin)}"
    etag = f'"d{design_id}-r{number}-{fmt}{how}"'  # a revision never changes: its files neither
    headers = {
        "ETag": etag,
        "Cache-Control": "private, max-age=86400" if origin is None else "private, no-cache",
        "Content-Disposition": content_disposition(f"{site}-d{design_id}-r{number}-desired", fmt),
    }
    if request.headers.get("if-none-match", "").strip() in (etag, "*"):
        with ctx.db.read() as session:  # still 404 for a revision that does not exist
            store.get_revision(
                session, store.get_design(session, store.get_site(session, site), design_id), number
            )
        return Response(status_code=304, headers=headers)
    if fmt == "png":
        maps = _revision_maps(ctx, site, design_id, number)
        cost = export_cost(fmt, maps["desired"].frame)
        check_cost(ctx.settings, who.role, cost)
        with ctx.budget.admit(ctx.settings, who.token_id, cost):
            data = _picture(ctx, "heights", maps)
        return Response(data, media_type=MEDIA[fmt], headers=headers)
    return _cached_desired(ctx, who, site, design_id, number, fmt, headers, coordinates, origin)


def _local_origin_m(ctx: Context, site: str) -> tuple[float, float, float]:
    with ctx.db.read() as session:
        return store.site_local_origin_m(store.get_site(session, site))


def _cached_desired(
    ctx: Context,
    who: Principal,
    site: str,
    design_id: int,
    number: int,
    fmt: str,
    headers: dict[str, str],
    coordinates: str | None = None,
    origin: tuple[float, float, float] | None = None,
) -> Response:
    """The export, counted and bounded per role (service.http.export_budget) and made once
    (service.http.export_cache)."""
    deadline = Deadline(ctx.settings.export_timeout_s)
    with ctx.db.read() as session:
        site_row = store.get_site(session, site)
        revision = store.get_revision(
            session, store.get_design(session, site_row, design_id), number
        )
        basis = queries.export_basis(site_row, revision)
    cost = export_cost(fmt, basis.frame)
    check_cost(ctx.settings, who.role, cost)
    if fmt == "stl":  # float32 local vertices: the name says what to add back
        stem = _mesh_stem(site, design_id, number, fmt, basis.frame, origin)
        headers = {**headers, "Content-Disposition": content_disposition(stem, fmt)}
    created_at = basis.created_at  # LandXML is dated with the revision
    name = f"{site}-d{design_id}-r{number}"  # names the file's surfaces and objects
    key = ctx.exports.key(
        name,
        repr(coordinates),
        repr(origin),
        basis.desired_sha256,
        basis.part_sha256,
        repr(basis.design_line),
        repr(basis.frame),
        repr(created_at),
        "map"
        if fmt in MAP_FORMATS
        else f"{type(ctx.engine).__module__}.{type(ctx.engine).__qualname__}",
    )

    def make() -> bytes:
        deadline.check(f"the {fmt} export")  # it may have waited for another export
        maps = _revision_maps(ctx, site, design_id, number)
        if fmt in MAP_FORMATS:
            return encode_map(maps["desired"], fmt)
        memory = child_memory_bytes(ctx.settings, who.role, fmt)
        export = exporter(
            ctx.engine, ctx.settings.design_engine, fmt, memory_bytes=memory, deadline=deadline
        )
        return _engine_call(
            export,
            fmt,
            maps["desired"],
            maps["part"],
            maps["design_line_xy"],
            created_at=created_at,
            name=name,
            existing=maps["current"],  # the ground the revision was designed on
            coordinates=coordinates,
            origin_m=origin,
        )

    admit = functools.partial(ctx.budget.admit, ctx.settings, who.token_id, cost)
    handle, size = ctx.exports.open(key, fmt, make, admit)
    return StreamingResponse(
        chunks(handle),
        media_type=MEDIA[fmt],
        headers={**headers, "Content-Length": str(size)},
    )


@router.get("/revisions/{number}/desired/offset")
def get_desired_offset(
    site: SiteName,
    design_id: DesignId,
    number: RevisionNumber,
    format: Literal["stl", "ply", "glb", "obj"] = "stl",
    ctx: Context = Depends(get_context),
    who: Principal = Depends(get_principal),
) -> Response:
    """The sidecar of a mesh download (JSON): its CRS and the offset_m to add to every vertex
    to get site coordinates (design.exports.offset_json)."""
    who.require("read", site)
    with ctx.db.read() as session:
        site_row = store.get_site(session, site)
        store.get_revision(session, store.get_design(session, site_row, design_id), number)
        frame, origin = store.site_frame(site_row), store.site_local_origin_m(site_row)
    name = _mesh_stem(site, design_id, number, format, frame, origin)
    return Response(
        offset_json(frame, format, name=name, origin_m=origin),
        media_type="application/json",
        headers={"Cache-Control": "private, no-cache"},
    )


def _mesh_stem(
    site: str,
    design_id: int,
    number: int,
    fmt: str,
    frame: MapFrame,
    origin: tuple[float, float, float] | None,
) -> str:
    """The download's name without extension; an STL's also names its offset."""
    stem = f"{site}-d{design_id}-r{number}-desired"
    if fmt != "stl":
        return stem
    return f"{stem}-{offset_text(mesh_origin_m(frame, fmt, origin_m=origin))}"


@router.get(
    "/revisions/{number}/parts",
    response_class=Response,
    responses={200: {"content": content_of(PART_FORMATS)}},
)
def get_parts(
    site: SiteName,
    design_id: DesignId,
    number: RevisionNumber,
    request: Request,
    format: Literal["json", "npy"] | None = None,
    ctx: Context = Depends(get_context),
    who: Principal = Depends(get_principal),
) -> Response:
    """The part layer of a revision (design/parts.py: 0 outside, 1 swale, 2 front face,
    3 crest, 4 back face): NPY of uint8 labels, or the JSON map with the labels as float32."""
    who.require("read", site)
    fmt = negotiate(format, request.headers.get("accept"), PART_FORMATS)
    with ctx.db.read() as session:
        site_row = store.get_site(session, site)
        revision = store.get_revision(
            session, store.get_design(session, site_row, design_id), number
        )
        frame = store.site_frame(site_row)
        part = store.part_array(revision, frame)
    return Response(
        encode_parts(part, frame, fmt),
        media_type=MEDIA[fmt],
        headers={
            "Cache-Control": "private, max-age=86400",  # a revision never changes
            "Content-Disposition": content_disposition(f"{site}-d{design_id}-r{number}-parts", fmt),
        },
    )


@router.get("/revisions/{number}/line", response_model=DesignLinePublic)
def get_line(
    site: SiteName,
    design_id: DesignId,
    number: RevisionNumber,
    ctx: Context = Depends(get_context),
    who: Principal = Depends(get_principal),
) -> DesignLinePublic:
    """The design line of a revision: [x, y] vertices in site coordinates [m]."""
    who.require("read", site)
    with ctx.db.read() as session:
        design = store.get_design(session, store.get_site(session, site), design_id)
        return design_line_public(store.get_revision(session, design, number))


@router.get(
    "/revisions/{number}/pictures/{kind}",
    response_class=Response,
    responses={200: {"content": file_content(("png",))}},  # bytes in a generated client
)
def get_picture(
    site: SiteName,
    design_id: DesignId,
    number: RevisionNumber,
    kind: Literal["cutfill", "error", "section"],
    ctx: Context = Depends(get_context),
    who: Principal = Depends(get_principal),
) -> Response:
    """A PNG picture of the revision: cut/fill, error map or a section."""
    who.require("read", site)
    return Response(
        _picture(ctx, kind, _revision_maps(ctx, site, design_id, number)),
        media_type="image/png",
        headers={
            "Content-Disposition": content_disposition(
                f"{site}-d{design_id}-r{number}-{kind}", "png"
            )
        },
    )


CHECKS_FORMATS = ("json", "png")


@router.get(
    "/revisions/{number}/checks",
    response_class=Response,
    responses={200: {"content": {MEDIA[f]: {} for f in CHECKS_FORMATS}}},
)
def get_checks(
    site: SiteName,
    design_id: DesignId,
    number: RevisionNumber,
    request: Request,
    format: Literal["json", "png"] | None = None,
    ctx: Context = Depends(get_context),
    who: Principal = Depends(get_principal),
) -> Response:
    """Design checks of a revision (docs/design.md, Design checks): does the swale drain and
    carry the design storm, where water ponds on the design and on the survey that caused
    the revision, do the faces stand in the spec's soil. JSON, or a PNG plan of them."""
    from embank.design.checks import stops_draining

    who.require("read", site)
    fmt = negotiate(format, request.headers.get("accept"), CHECKS_FORMATS)
    with ctx.db.read() as session:
        site_row = store.get_site(session, site)
        design = store.get_design(session, site_row, design_id)
        revision = store.get_revision(session, design, number)
        basis = queries.checks_basis(
            session, site_row, design, revision, ctx.db.state_caches(), kept=fmt == "json"
        )
        drained = revision_checks.previous_drains(session, design_id, number)
    if isinstance(basis, ChecksInputs):
        if fmt == "png":
            checks = getattr(ctx.engine, "checks", None)
            if checks is None:
                raise NotAcceptable("design checks are not available in this installation")
            return Response(
                checks(
                    "png", basis.spec, key=(site, design_id, number), **basis.maps, **basis.free
                ),
                media_type="image/png",
                headers={"Cache-Control": "private, max-age=86400"},
            )
        report = _report_kept_now(ctx, basis)
    else:
        report = basis
    body = {
        "design_id": design_id,
        "revision": number,
        **report,
        "previous_drains": drained,
        "stops_draining": stops_draining(drained, report["counts"]["drains"]),
    }
    return Response(
        json.dumps(body),
        media_type="application/json",
        headers={"Cache-Control": "private, max-age=86400"},
    )


def _report_kept_now(ctx: Context, inputs: ChecksInputs) -> CheckReport:
    """The checks of a revision stored before its report was kept (migration 0006): made
    once, then kept with it."""
    report = revision_checks.report_of(ctx.engine, inputs.spec, **inputs.maps, **inputs.free)
    if report is None:
        raise NotAcceptable("design checks are not available in this installation")
    with ctx.db.write() as session:
        revision_checks.keep_report(session, inputs.revision_id, report)
    return report


def _revision_maps(ctx: Context, site: str, design_id: int, number: int) -> RevisionMaps:
    """The maps of one revision, with the survey that caused it as 'current'."""
    with ctx.db.read() as session:
        site_row = store.get_site(session, site)
        design = store.get_design(session, site_row, design_id)
        revision = store.get_revision(session, design, number)
        return queries.revision_maps(session, site_row, design, revision, ctx.db.state_caches())


def _picture(ctx: Context, kind: str, maps: RevisionMaps) -> bytes:
    return _engine_call(ctx.engine.picture, kind, **maps)


def _engine_call(fn, *args, **kwargs) -> bytes:
    try:
        return fn(*args, **kwargs)
    except (ImportError, NotImplementedError) as exc:
        raise NotAcceptable(
            f"this representation is not available in this installation: {exc}"
        ) from None


@router.get("/progress", response_model=ProgressPublic)
def get_progress(
    site: SiteName,
    design_id: DesignId,
    ctx: Context = Depends(get_context),
    who: Principal = Depends(get_principal),
) -> ProgressPublic:
    """Progress of the latest revision against the site's fused state (after its latest survey)."""
    who.require("read", site)
    revision, survey_id, maps = _latest_maps(ctx, site, design_id)
    progress = progress_of(maps["original"], maps["current"], maps["desired"], maps["part"])
    return ProgressPublic(
        design_id=design_id,
        revision=revision,
        survey_id=survey_id,
        moved_share=progress.moved_share if progress.moved_share is not None else 0.0,
        mean_error_m=progress.mean_error_m,
        mean_error_by_part_m=ErrorsByPartPublic(**progress.mean_error_by_part_m),
        p95_abs_error_m=progress.p95_abs_error_m,
        error_cells=progress.error_cells,
    )


@router.get(
    "/progress/error-map",
    response_class=Response,
    responses={200: {"content": content_of(MAP_FORMATS)}},
)
def get_error_map(
    site: SiteName,
    design_id: DesignId,
    request: Request,
    format: Literal["json", "tif", "tiff", "npy", "png"] | None = None,
    ctx: Context = Depends(get_context),
    who: Principal = Depends(get_principal),
) -> Response:
    """Signed error of the latest survey against the latest desired map, along its normal [m]."""
    who.require("read", site)
    fmt = negotiate(format, request.headers.get("accept"), MAP_FORMATS)
    _, _, maps = _latest_maps(ctx, site, design_id)
    disposition = {"Content-Disposition": content_disposition(f"{site}-d{design_id}-error", fmt)}
    if fmt == "png":
        return Response(_picture(ctx, "error", maps), media_type="image/png", headers=disposition)
    error = ElevationMap(maps["desired"].frame, error_map_m(maps["current"], maps["desired"]))
    return Response(encode_map(error, fmt), media_type=MEDIA[fmt], headers=disposition)


def _latest_maps(ctx: Context, site: str, design_id: int) -> tuple[int, int, RevisionMaps]:
    """(revision number, survey id, maps) of the latest revision against the latest survey."""
    with ctx.db.read() as session:
        site_row = store.get_site(session, site)
        design = store.get_design(session, site_row, design_id)
        return queries.latest_maps(session, site_row, design, ctx.db.state_caches())
