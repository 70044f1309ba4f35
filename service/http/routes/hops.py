"""Grasshopper Hops components served by the service (schemas/hops.py has the protocol).

In Grasshopper, a Hops component with the path ``http://HOST:8000/hops/embankment`` (or
``/hops/upload_survey``, ``/hops/latest_revision``) reads its inputs and outputs from ``GET``
and solves by ``POST``. Auth is the API's: the ``token`` input (a Panel holding
``emb_...``), an ``Authorization: Bearer`` header, or the ``RhinoComputeKey`` header (Hops'
API key setting), with the same roles as the REST routes.
Metadata needs no token (like /openapi.json). A solve without a valid token is refused
before its body is read (service.http.auth_first); the body, at most ``hops_max_bytes``, is
parsed in a parse thread (service.http.bodies) and nests at most 64 levels. Errors come
back as Hops errors (HTTP 200 with ``errors``) for inputs a solver refuses, and as
problem+json for auth, limits, a missing component, a body that is no solve, and an id,
step or source out of range (422 naming the input); every problem on a Hops path carries
Hops' ``values`` and ``errors`` too (service.http.limits.problem_body), so the
component shows it. An embankment that does not balance is a Hops warning.
"""

from __future__ import annotations

import io
import json
from typing import Any, get_args

import numpy as np
from fastapi import APIRouter, Depends, Request, Response
from fastapi.concurrency import run_in_threadpool

from embank.design.spec_fields import PARAMETERS
from embank.schemas.hops import (
    HopsComponent,
    HopsInputError,
    HopsParam,
    item,
    outputs,
    read_inputs,
    reply,
)
from embank.schemas.maps import MAX_JSON_DEPTH
from embank.schemas.service import MAX_ID, MAX_NUMBER, SurveySource
from embank.service.errors import DOMAIN_ERRORS, NotFound, ServiceError
from embank.service.http.auth_first import authorization
from embank.service.http.bodies import BodyTooDeep, json_document, off_loop
from embank.service.http.context import Context, get_context, principal_of
from embank.service.http.export_budget import (
    REFUSALS,
    Deadline,
    check_cost,
    child_memory_bytes,
    export_cost,
)
from embank.service.http.export_child import hops_meshes, run_in_child
from embank.service.http.hops_curve import curve_vertices
from embank.service.http.routes.preview import previewed
from embank.service.http.views import revision_public, survey_public
from embank.service.ingest.upload import SurveyUpload, handle_upload
from embank.service.storage import queries, store

router = APIRouter(tags=["hops"])
SOURCES = get_args(SurveySource)
INTEGER_RANGES = {"design": (0, MAX_ID), "survey": (0, MAX_ID), "step": (0, MAX_NUMBER)}


class HopsBodyError(ServiceError):
    status, slug, title = 422, "hops-body", "Bad Hops request"


TOKEN = HopsParam("token", "Text", "an embank API token (emb_...)", optional=True, default="")
SITE = HopsParam("site", "Text", "the site's name")
STEP = HopsParam(
    "step", "Integer", "keep every step-th cell (thins large maps)", optional=True, default=1
)
SECTION = {  # Hops input -> dotted spec path (design/spec.py)
    "swale_depth": "swale.depth_m",
    "swale_width": "swale.bottom_width_m",
    "side_slope": "swale.side_slope_deg",
    "front_slope": "front_face.slope_deg",
    "crest_height": "crest.height_m",
    "crest_width": "crest.width_m",
    "back_slope": "back_face.slope_deg",
}
SECTION_DOC = {
    "swale_depth": "swale depth below the terrain [m]",
    "swale_width": "swale bottom width dxB [m]",
    "side_slope": "swale side slope [deg]",
    "front_slope": "front face slope [deg]",
    "crest_height": "crest height above the terrain [m] (the free parameter's start)",
    "crest_width": "crest width dxC [m]",
    "back_slope": "back face slope [deg]",
}


def _section_input(name: str) -> HopsParam:
    """A section parameter as a slider: its spec default and range (design.spec_fields)."""
    spec = PARAMETERS[SECTION[name]]
    return HopsParam(
        name,
        "Number",
        SECTION_DOC[name],
        optional=True,
        default=spec.default,
        minimum=spec.range.low,
        maximum=spec.range.high,
        default_is_hint=True,
    )


MESH_OUT = HopsParam("mesh", "Mesh", "the desired surface (site coordinates, m)")
VOLUME_OUTS = (
    HopsParam("cut", "Number", "cut volume [m3] (bank)"),
    HopsParam("fill", "Number", "fill volume [m3] (placed)"),
    HopsParam("free_value", "Number", "the balanced value of the free parameter"),
)
COMPONENTS = {
    c.uri: c
    for c in (
        HopsComponent(
            uri="/hops/embankment",
            name="Embankment",
            nickname="Embank",
            description="A balanced embankment on the site's survey: the design line and the "
            "section parameters in, the desired mesh, cut, fill, free value and parts out. "
            "Computed and not stored (the design's preview).",
            inputs=(
                TOKEN,
                SITE,
                HopsParam(
                    "points",
                    "Point",
                    "the design line's vertices (or a curve)",
                    list=True,
                    optional=True,
                ),
                HopsParam(
                    "curve",
                    "Curve",
                    "the design line as a curve (or points): a polyline gives its vertices, "
                    "another curve is sampled every cell",
                    optional=True,
                ),
                HopsParam(
                    "design",
                    "Integer",
                    "a design whose spec to start from (0: the example spec)",
                    optional=True,
                    default=0,
                ),
                HopsParam(
                    "survey",
                    "Integer",
                    "survey id (0: the site's latest)",
                    optional=True,
                    default=0,
                ),
                *(_section_input(name) for name in SECTION),
                STEP,
            ),
            outputs=(
                MESH_OUT,
                *VOLUME_OUTS,
                HopsParam(
                    "parts", "Mesh", "one mesh per part, in the order of part_names", list=True
                ),
                HopsParam("part_names", "Text", "swale, front_face, crest, back_face", list=True),
            ),
        ),
        HopsComponent(
            uri="/hops/upload_survey",
            name="Upload survey",
            nickname="Survey",
            description="Points (a scan, a drone cloud) gridded on the site's frame and stored "
            "as a survey; every active design gets a new revision.",
            inputs=(
                TOKEN,
                SITE,
                HopsParam("points", "Point", "surveyed points, site coordinates [m]", list=True),
                HopsParam(
                    "source", "Text", "drone, excavator or manual", optional=True, default="manual"
                ),
            ),
            outputs=(
                HopsParam("survey", "Integer", "the new survey's id"),
                HopsParam("valid_share", "Number", "share of the site's cells with a height"),
                HopsParam("jobs", "Integer", "the revision jobs it queued", list=True),
            ),
        ),
        HopsComponent(
            uri="/hops/latest_revision",
            name="Latest revision",
            nickname="Revision",
            description="The newest revision of a design: desired mesh, design line, volumes.",
            inputs=(
                TOKEN,
                SITE,
                HopsParam("design", "Integer", "the design's id"),
                STEP,
            ),
            outputs=(
                HopsParam("number", "Integer", "the revision's number"),
                MESH_OUT,
                HopsParam("line", "Curve", "the design line (a polyline on the surface)"),
                *VOLUME_OUTS,
                HopsParam("balanced", "Boolean", "whether cut and fill balance"),
            ),
        ),
    )
}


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


def _pointer_path(pointer: str) -> str:
    """The component path of a pointer: a uri (http://host/hops/x?a) or a path."""
    path = pointer.split("://", 1)[-1]
    path = "/" + path.split("/", 1)[1] if "://" in pointer and "/" in path else path
    path = path if path.startswith("/") else "/" + path
    return path.split("?")[0].rstrip("/") or "/"


def _read_solve(component: HopsComponent | None, body: bytes) -> tuple[HopsComponent, dict]:
    """(component, inputs) of a solve body, for a parse thread: the body's document is
    dropped here, only the inputs' values are kept. Raises HopsBodyError, BodyTooDeep,
    NotFound (an unknown pointer) or HopsInputError (a Hops answer with errors)."""
    try:
        document = json_document(body)
    except ValueError:
        document = None
    if not isinstance(document, dict):
        raise HopsBodyError("the solve body must be a JSON object with 'values'")
    if component is None:
        component = _component(_pointer_path(str(document.get("pointer") or "")))
    try:
        return component, read_inputs(component, document)
    except RecursionError:  # an input's data is JSON text of its own
        raise BodyTooDeep(
            f"an input's data nests too deeply for the parser (at most {MAX_JSON_DEPTH} levels)"
        ) from None


async def _solve(component: HopsComponent | None, request: Request, ctx: Context):
    body = await request.body()
    try:
        component, inputs = await off_loop(request.scope, _read_solve, component, body)
    except HopsInputError as exc:
        return _errors(str(exc))
    finally:
        del body
    header = authorization(request.scope)
    token = inputs.get("token") or ""
    who = await principal_of(ctx, header if header or not token else f"Bearer {token}")
    _check_inputs(inputs)
    solver = {
        "/hops/embankment": _embankment,
        "/hops/upload_survey": _upload_survey,
        "/hops/latest_revision": _latest_revision,
    }[component.uri]
    try:
        values = await run_in_threadpool(solver, ctx, who, inputs)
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


def _embankment(ctx: Context, who, inputs: dict) -> dict[str, Any]:
    site = inputs["site"]
    who.require("read", site)
    from importlib.resources import files

    design_id = inputs["design"] or None
    spec = None
    if design_id is None:
        spec = json.loads(files("embank.examples").joinpath("s-curve.json").read_text())
    overrides: dict[str, Any] = {"design_line": _design_line(ctx, site, inputs)}
    overrides |= {SECTION[k]: inputs[k] for k in SECTION if inputs.get(k) is not None}
    step = inputs["step"] or 1
    with previewed(
        ctx,
        who,
        site,
        "hops",
        step,
        design_id=design_id,
        spec=spec,
        overrides=overrides,
        survey_id=inputs["survey"] or None,
    ) as done:
        result = done.result
        meshes = _meshes(ctx, who, result.desired, result.part, step, done.deadline)
    names = [n for n in ("swale", "front_face", "crest", "back_face") if n in meshes]
    return {
        "warnings": _balance_warnings(result),
        "mesh": meshes.get("desired"),
        **_volumes(result.volumes.cut_m3, result.volumes.fill_m3, result.free_value),
        "parts": [meshes[n] for n in names],
        "part_names": [item("Text", n) for n in names],
    }


def _design_line(ctx: Context, site: str, inputs: dict) -> list[list[float]]:
    """The design line's x, y vertices from the points input or the curve input (one of the
    two), a curve sampled at the site's cell size (service.http.hops_curve)."""
    points, curve = inputs["points"], inputs["curve"]
    if bool(points) == (curve is not None):
        raise HopsInputError(
            "give the design line as input 'points' or as input 'curve' of Embankment, "
            f"not {'both' if points else 'neither'}"
        )
    if points:
        return [list(p[:2]) for p in points]
    with ctx.db.read() as session:
        frame = store.site_frame(store.get_site(session, site))
    return curve_vertices("curve", curve, frame.resolution_m).tolist()


def _balance_warnings(result) -> list[str]:
    """The warning Hops shows (orange) when the free parameter found no balance."""
    if result.balanced:
        return []
    return [
        f"the design does not balance: {abs(result.imbalance_m3):,.1f} m3 of soil "
        f"{'missing' if result.imbalance_m3 > 0 else 'left over'} at {result.free_parameter} "
        f"= {result.free_value:g} (cut {result.volumes.cut_m3:,.1f} m3, fill "
        f"{result.volumes.fill_m3:,.1f} m3)"
    ]


def _upload_survey(ctx: Context, who, inputs: dict) -> dict[str, Any]:
    from embank.terrain.gridding import grid_points

    site = inputs["site"]
    who.require("upload_survey", site)
    source = inputs["source"] or "manual"
    points = np.asarray(inputs["points"], dtype=np.float64).reshape(-1, 3)
    with ctx.db.read() as session:
        frame = store.site_frame(store.get_site(session, site))
    elevation = grid_points(points, frame=frame, min_points=1)
    out = io.BytesIO()
    np.save(out, np.asarray(elevation.z_m, dtype=np.float32), allow_pickle=False)
    upload = SurveyUpload(site, out.getvalue(), "npy", source, role=who.role)  # taken now
    survey = handle_upload(ctx.uploads, upload, survey_public).answer
    return {
        "survey": item("Integer", survey.id),
        "valid_share": item("Number", survey.valid_share),
        "jobs": [item("Integer", j) for j in survey.jobs],
    }


def _latest_revision(ctx: Context, who, inputs: dict) -> dict[str, Any]:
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
        meshes = _meshes(ctx, who, desired, part, step, deadline)
    volumes = public.volumes
    return {
        "number": item("Integer", public.number),
        "mesh": meshes.get("desired"),
        "line": _geometry("Curve", _polyline(desired, line)),
        **_volumes(volumes.get("cut_m3", 0.0), volumes.get("fill_m3", 0.0), public.free_value),
        "balanced": item("Boolean", bool(public.balanced)),
    }


def _volumes(cut_m3: float, fill_m3: float, free_value: float) -> dict:
    return {
        "cut": item("Number", float(cut_m3)),
        "fill": item("Number", float(fill_m3)),
        "free_value": item("Number", float(free_value)),
    }


def _meshes(ctx: Context, who, desired, part, step: int, deadline: Deadline) -> dict:
    """The tree items of the rhino3dm meshes of every step-th cell, made in a child process
    (service.http.export_child: rhino3dm's Encode holds the GIL) inside the caller's budget
    (service.http.export_budget: counted as format "hops")."""
    encoded = run_in_child(
        hops_meshes,
        desired,
        part,
        step,
        memory_bytes=child_memory_bytes(ctx.settings, who.role, "hops"),
        timeout_s=deadline.remaining_s(),
        what="the Hops meshes",
    )
    return {name: item("Mesh", data) for name, data in encoded.items()}


def _polyline(desired, line_xy: np.ndarray):
    import rhino3dm

    z = np.nan_to_num(desired.sample_bilinear(line_xy[:, 0], line_xy[:, 1]), nan=0.0)
    polyline = rhino3dm.Polyline(len(line_xy))
    for (x, y), height in zip(line_xy.tolist(), np.asarray(z, float).tolist(), strict=True):
        polyline.Add(x, y, height)
    return polyline.ToPolylineCurve()


def _geometry(param_type: str, obj) -> dict | None:
    """The tree item of a rhino3dm object (its Encode() JSON); None (no item) for None."""
    return None if obj is None else item(param_type, obj.Encode())
