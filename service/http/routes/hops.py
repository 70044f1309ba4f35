"""Grasshopper Hops components served by the service (schemas/hops.py has the protocol,
service/http/hops_components.py the components, docs/hops.md examples of each).

In Grasshopper, a Hops component with the path ``http://HOST:8000/hops/embankment`` (or
``/hops/site``, ``/hops/survey``, ...) reads its inputs and outputs from ``GET`` and solves
by ``POST /solve`` with the component in ``pointer`` (or ``POST`` to its own path). Auth is
the API's: the ``token`` input (a Panel holding ``emb_...``), an ``Authorization: Bearer``
header, or the ``RhinoComputeKey`` header (Hops' API key setting), with the same roles as
the REST routes.
Metadata needs no token (like /openapi.json). A solve without a valid token is refused
before its body is read (service.http.auth_first); the body, at most ``hops_max_bytes``
(the Survey component's ``hops_survey_max_bytes``), is parsed in a parse thread
(service.http.bodies) and nests at most 64 levels. Geometry is in the document's
``modelunits`` both ways (service.http.hops_units). Errors come back as Hops errors (HTTP
200 with ``errors``) for inputs a solver refuses, and as problem+json for auth, limits, a
missing component, a body that is no solve, and an id, step or source out of range (422
naming the input); every problem on a Hops path carries Hops' ``values`` and ``errors``
too (service.http.limits.problem_body), so the component shows it. An embankment that does
not balance is a Hops warning.
"""

from __future__ import annotations

import io
import json
from typing import Any, get_args

import numpy as np
from fastapi import APIRouter, Depends, Request, Response
from fastapi.concurrency import run_in_threadpool

from embank.schemas.hops import (
    HopsComponent,
    HopsInputError,
    item,
    outputs,
    pointer_path,
    read_inputs,
    reply,
)
from embank.schemas.maps import MAX_JSON_DEPTH
from embank.schemas.service import MAX_ID, MAX_NUMBER, SurveySource
from embank.service.errors import DOMAIN_ERRORS, NotFound, ServiceError
from embank.service.http import hops_design
from embank.service.http.auth_first import authorization
from embank.service.http.bodies import BodyTooDeep, json_document, off_loop
from embank.service.http.context import Context, get_context, principal_of
from embank.service.http.export_budget import REFUSALS, Deadline, check_cost, export_cost
from embank.service.http.hops_components import COMPONENTS
from embank.service.http.hops_geometry import (
    line_on_surface,
    meshes,
    point_item,
    polyline_item,
)
from embank.service.http.hops_units import metres_per_unit
from embank.service.http.views import revision_public, survey_public
from embank.service.ingest.maps_in import RHINO_FORMAT
from embank.service.ingest.rhino_points import rhino_body
from embank.service.ingest.upload import SurveyUpload, handle_upload
from embank.service.storage import queries, store

router = APIRouter(tags=["hops"])
SOURCES = get_args(SurveySource)
INTEGER_RANGES = {
    "design": (0, MAX_ID),
    "survey": (0, MAX_ID),
    "step": (0, MAX_NUMBER),
    "revision": (0, MAX_NUMBER),
}


class HopsBodyError(ServiceError):
    status, slug, title = 422, "hops-body", "Bad Hops request"


@router.get("/hops", include_in_schema=False)
async def list_hops_components() -> list[dict]:
    return [c.metadata() for c in COMPONENTS.values()]


@router.get("/hops/{name}", include_in_schema=False)
async def get_hops_component(name: str) -> dict:
    return _component(f"/hops/{name}").metadata()


@router.post("/hops/{name}", include_in_schema=False)
async def solve_hops_component(name: str, request: Request, ctx: Context = Depends(get_context)):
    return await _solve(_component(f"/hops/{name}"), request, ctx)


@router.post("/solve", include_in_schema=False)
async def solve_hops_pointer(request: Request, ctx: Context = Depends(get_context)):
    """Hops' other way of solving: the component's uri in the body's "pointer"."""
    return await _solve(None, request, ctx)


def _component(uri: str) -> HopsComponent:
    if uri not in COMPONENTS:
        raise NotFound(f"no Hops component {uri!r}; offered: {', '.join(COMPONENTS)}")
    return COMPONENTS[uri]


def _read_solve(component: HopsComponent | None, body: bytes) -> tuple[HopsComponent, dict, float]:
    """(component, inputs, metres per document unit) of a solve body, for a parse thread:
    the body's document is dropped here, only the inputs' values are kept. Raises
    HopsBodyError, BodyTooDeep, NotFound (an unknown pointer) or HopsInputError (a Hops
    answer with errors: an input, or modelunits, the service cannot take)."""
    try:
        document = json_document(body)
    except ValueError:
        document = None
    if not isinstance(document, dict):
        raise HopsBodyError("the solve body must be a JSON object with 'values'")
    if component is None:
        component = _component(pointer_path(str(document.get("pointer") or "")))
    unit_m = metres_per_unit(document.get("modelunits"))
    try:
        return component, read_inputs(component, document), unit_m
    except RecursionError:  # an input's data is JSON text of its own
        raise BodyTooDeep(
            f"an input's data nests too deeply for the parser (at most {MAX_JSON_DEPTH} levels)"
        ) from None


async def _solve(component: HopsComponent | None, request: Request, ctx: Context):
    body = await request.body()
    try:
        component, inputs, unit_m = await off_loop(request.scope, _read_solve, component, body)
    except HopsInputError as exc:
        return _errors(str(exc))
    finally:
        del body
    header = authorization(request.scope)
    token = inputs.get("token") or ""
    who = await principal_of(ctx, header if header or not token else f"Bearer {token}")
    _check_inputs(inputs)
    solver = SOLVERS[component.uri]
    try:
        values = await run_in_threadpool(solver, ctx, who, inputs, unit_m)
    except ServiceError as exc:
        if exc.status in (401, 403) or isinstance(exc, REFUSALS):  # 413, 429, 503 as HTTP
            raise
        return _errors(f"{exc.title}: {exc.detail}")
    except DOMAIN_ERRORS as exc:
        return _errors(str(exc))
    warnings = values.pop("warnings", None)
    answer = outputs(component, values, warnings)
    return Response(json.dumps(answer), media_type="application/json")


def _check_inputs(inputs: dict) -> None:
    """HopsBodyError (422) naming the input whose value no solver may take: an id or a
    step outside what the database and Hops' Int32 hold, a survey source not offered."""
    for name, (low, high) in INTEGER_RANGES.items():
        value = inputs.get(name)
        if value is not None and not low <= value <= high:
            raise HopsBodyError(f"input {name!r} is {value:,}, outside {low:,} .. {high:,}")
    source = inputs.get("source")
    if source and source not in SOURCES:
        raise HopsBodyError(f"input 'source' is {source[:40]!r}, not one of {', '.join(SOURCES)}")


def _errors(message: str) -> Response:
    """A Hops answer with an error: the component turns red and shows the message."""
    return Response(json.dumps(reply(errors=[message])), media_type="application/json")


def _site(ctx: Context, who, inputs: dict, unit_m: float) -> dict[str, Any]:
    site = inputs["site"]
    who.require("read", site)
    step = inputs["step"] or 1
    deadline = Deadline(ctx.settings.export_timeout_s)
    with ctx.db.read() as session:
        site_row = store.get_site(session, site)
        frame = store.site_frame(site_row)
        designs = queries.designs_of(session, site_row, state="active")
        listed = [(d.id, d.name) for d in designs]
        surveyed = store.latest_survey(session, site_row.id) is not None
    ground: dict[str, dict] = {}
    cost = export_cost("hops", frame, step=step)
    check_cost(ctx.settings, who.role, cost)
    with ctx.budget.admit(ctx.settings, who.token_id, cost):
        if surveyed:
            with ctx.db.read() as session:
                basis = queries.preview_basis(session, site, None, None, ctx.db.state_caches())
            ground = meshes(ctx, who, basis.current, None, step, deadline, unit_m)
    x0, y0 = frame.origin_x_m, frame.origin_y_m
    x1, y1 = x0 + frame.cols * frame.resolution_m, y0 + frame.rows * frame.resolution_m
    corners = np.array([(x0, y0, 0.0), (x1, y0, 0.0), (x1, y1, 0.0), (x0, y1, 0.0)])
    return {
        "warnings": [] if surveyed else [f"site {site!r} has no survey yet: no ground mesh"],
        "origin": point_item((x0, y0, 0.0), unit_m),
        "resolution": item("Number", float(frame.resolution_m)),
        "rows": item("Integer", frame.rows),
        "cols": item("Integer", frame.cols),
        "boundary": polyline_item(corners, unit_m, closed=True),
        "ground": ground.get("desired"),
        "designs": [item("Integer", i) for i, _ in listed],
        "design_names": [item("Text", n) for _, n in listed],
    }


def _survey(ctx: Context, who, inputs: dict, unit_m: float) -> dict[str, Any]:
    """Meshes and point clouds, decoded and gridded in a decode worker (service.ingest.
    rhino_points)."""
    site = inputs["site"]
    who.require("upload_survey", site)
    body = rhino_body(inputs["geometry"], unit_m)
    inputs["geometry"] = None  # the texts: not held while the worker decodes
    upload = SurveyUpload(site, body, RHINO_FORMAT, inputs["source"] or "drone", role=who.role)
    del body
    return _stored(handle_upload(ctx.uploads, upload, survey_public).answer)


def _upload_survey(ctx: Context, who, inputs: dict, unit_m: float) -> dict[str, Any]:
    from embank.terrain.gridding import grid_points

    site = inputs["site"]
    who.require("upload_survey", site)
    source = inputs["source"] or "manual"
    points = np.asarray(inputs["points"], dtype=np.float64).reshape(-1, 3) * unit_m
    with ctx.db.read() as session:
        frame = store.site_frame(store.get_site(session, site))
    elevation = grid_points(points, frame=frame, min_points=1)
    out = io.BytesIO()
    np.save(out, np.asarray(elevation.z_m, dtype=np.float32), allow_pickle=False)
    upload = SurveyUpload(site, out.getvalue(), "npy", source, role=who.role)  # taken now
    return _stored(handle_upload(ctx.uploads, upload, survey_public).answer)


def _stored(survey) -> dict[str, Any]:
    return {
        "survey": item("Integer", survey.id),
        "valid_share": item("Number", survey.valid_share),
        "jobs": [item("Integer", j) for j in survey.jobs],
    }


def _latest_revision(ctx: Context, who, inputs: dict, unit_m: float) -> dict[str, Any]:
    site = inputs["site"]
    who.require("read", site)
    step = inputs["step"] or 1
    deadline = Deadline(ctx.settings.export_timeout_s)
    with ctx.db.read() as session:  # the frame first: a refusal decodes no map
        frame = store.site_frame(store.get_site(session, site))
    cost = export_cost("hops", frame, step=step)
    check_cost(ctx.settings, who.role, cost)
    with ctx.budget.admit(ctx.settings, who.token_id, cost):
        with ctx.db.read() as session:
            site_row = store.get_site(session, site)
            design = store.get_design(session, site_row, inputs["design"])
            revision = queries.latest_revision(session, design)
            desired = store.desired_map(revision, frame)
            part = store.part_array(revision, frame)
            line = store.design_line_xy(revision)
            public = revision_public(revision)
        found = meshes(ctx, who, desired, part, step, deadline, unit_m)
    volumes = public.volumes
    return {
        "number": item("Integer", public.number),
        "mesh": found.get("desired"),
        "line": polyline_item(line_on_surface(desired, line), unit_m),
        **hops_design.volume_items(
            volumes.get("cut_m3", 0.0), volumes.get("fill_m3", 0.0), public.free_value
        ),
        "balanced": item("Boolean", bool(public.balanced)),
    }


SOLVERS = {
    "/hops/site": _site,
    "/hops/survey": _survey,
    "/hops/upload_survey": _upload_survey,
    "/hops/embankment": hops_design.embankment,
    "/hops/preview": hops_design.preview,
    "/hops/save_spec": hops_design.save_spec,
    "/hops/latest_revision": _latest_revision,
    "/hops/checks": hops_design.checks,
}
