"""Compare two states of a site: two revisions of a design (their desired surfaces) or two
surveys. JSON gives the volumes between them (terrain.compare), PNG the difference in the
cut/fill picture's style (design.pictures), GeoTIFF the difference itself (float32, to - from,
NaN where either is unknown)."""

from __future__ import annotations

from typing import Any, Literal

from fastapi import APIRouter, Depends, Query, Request, Response

from embank.schemas.compare import RevisionsCompared, SurveysCompared, VolumesBetween
from embank.schemas.service import MAX_ID, MAX_NUMBER
from embank.service.auth import Principal
from embank.service.http.context import Context, get_context, get_principal
from embank.service.http.export_budget import ExportCost, check_cost, export_cost
from embank.service.http.maps_out import MEDIA, content_disposition, encode_map, negotiate
from embank.service.http.routes.params import DesignId, SiteName
from embank.service.http.views import revision_public, survey_public
from embank.service.storage import store
from embank.terrain.compare import Difference, difference
from embank.terrain.elevation_map import ElevationMap
from embank.terrain.frame import MapFrame

router = APIRouter(prefix="/v1/sites/{site}", tags=["compare"])

COMPARE_FORMATS = ("json", "png", "tif")
RESPONSES: dict[int | str, dict[str, Any]] = {
    200: {"content": {MEDIA["png"]: {}, MEDIA["tif"]: {}}}
}
# a revision and a survey never change: neither does a comparison of two
CACHE = {"Cache-Control": "private, max-age=86400"}


@router.get(
    "/designs/{design_id}/compare",
    response_model=RevisionsCompared,
    responses=RESPONSES,
)
def compare_revisions(
    site: SiteName,
    design_id: DesignId,
    request: Request,
    from_: int = Query(alias="from", ge=1, le=MAX_NUMBER, description="revision number"),
    to: int = Query(ge=1, le=MAX_NUMBER, description="revision number"),
    format: Literal["json", "png", "tif", "tiff"] | None = None,
    ctx: Context = Depends(get_context),
    who: Principal = Depends(get_principal),
) -> Response:
    """The desired surface of revision `to` against that of revision `from`: the volumes
    between them and each one's mean error by part as stored (JSON), or the difference map
    (PNG, GeoTIFF). from == to gives zero volumes."""
    who.require("read", site)
    fmt = negotiate(format, request.headers.get("accept"), COMPARE_FORMATS)
    with ctx.db.read() as session:
        site_row = store.get_site(session, site)
        design = store.get_design(session, site_row, design_id)
        first, second = (store.get_revision(session, design, n) for n in (from_, to))
        frame = store.site_frame(site_row)
        cost = _cost(ctx, who, fmt, frame)
        maps = (store.desired_map(first, frame), store.desired_map(second, frame))
        states: dict[str, object] = {"design_id": design_id, "from": revision_public(first)}
        states["to"] = revision_public(second)
    stem = f"{site}-d{design_id}-r{from_}-r{to}-compare"
    title = f"revision {to} - revision {from_}: cut (red), fill (blue)"
    return _answer(ctx, who, (fmt, cost), maps, (stem, title), (RevisionsCompared, states))


@router.get(
    "/surveys/compare",
    response_model=SurveysCompared,
    responses=RESPONSES,
)
def compare_surveys(
    site: SiteName,
    request: Request,
    from_: int = Query(alias="from", ge=1, le=MAX_ID, description="survey id"),
    to: int = Query(ge=1, le=MAX_ID, description="survey id"),
    format: Literal["json", "png", "tif", "tiff"] | None = None,
    ctx: Context = Depends(get_context),
    who: Principal = Depends(get_principal),
) -> Response:
    """Survey `to` against survey `from` on the cells both cover: the volumes between them
    (JSON) or the difference map (PNG, GeoTIFF). from == to gives zero volumes."""
    who.require("read", site)
    fmt = negotiate(format, request.headers.get("accept"), COMPARE_FORMATS)
    with ctx.db.read() as session:
        site_row = store.get_site(session, site)
        first, second = (store.get_survey(session, site_row, i) for i in (from_, to))
        frame = store.site_frame(site_row)
        cost = _cost(ctx, who, fmt, frame)
        maps = (store.survey_map(first, frame), store.survey_map(second, frame))
        states: dict[str, object] = {"from": survey_public(first, site_row)}
        states["to"] = survey_public(second, site_row)
    stem = f"{site}-survey{from_}-survey{to}-compare"
    title = f"survey {to} - survey {from_}: cut (red), fill (blue)"
    return _answer(ctx, who, (fmt, cost), maps, (stem, title), (SurveysCompared, states))


def _cost(ctx: Context, who: Principal, fmt: str, frame: MapFrame) -> ExportCost:
    """The cost of the answer, refused (413) over the role's export limits for a PNG or a
    GeoTIFF; the JSON, a few hundred bytes, is not refused but holds the memory of the two
    maps, as a GeoTIFF does, while it is made."""
    if fmt == "json":
        return export_cost("tif", frame)
    cost = export_cost(fmt, frame)
    check_cost(ctx.settings, who.role, cost)
    return cost


def _volumes(diff: Difference) -> dict:
    frame = diff.dz.frame
    return {
        "cut_m3": diff.cut_m3,
        "fill_m3": diff.fill_m3,
        "net_m3": diff.net_m3,
        "known_cells": diff.known_cells,
        "cells": frame.cell_count,
        "cell_area_m2": frame.cell_area_m2,
    }


def _answer(
    ctx: Context,
    who: Principal,
    asked: tuple[str, ExportCost],
    maps: tuple[ElevationMap, ElevationMap],
    names: tuple[str, str],
    states: tuple[type[VolumesBetween], dict[str, object]],
) -> Response:
    """The comparison in the format asked, made within the role's export budget (its cost):
    the JSON is the model of states with the volumes, names the file's stem and the PNG's
    title."""
    from embank.design.pictures import plan_png

    (fmt, cost), (stem, title), (model, fields) = asked, names, states
    with ctx.budget.admit(ctx.settings, who.token_id, cost):
        diff = difference(*maps)
        if fmt == "png":
            data = plan_png(maps[0], maps[1], title=title)
        elif fmt == "tif":
            data = encode_map(diff.dz, "tif")
        else:
            answer = model.model_validate({**fields, **_volumes(diff)})
            data = answer.model_dump_json(by_alias=True).encode()
    headers = {**CACHE, "Content-Disposition": content_disposition(stem, fmt)}
    return Response(data, media_type=MEDIA[fmt], headers=headers)
