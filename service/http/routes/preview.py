"""Preview: a design with parameter overrides (or a whole spec) on the site's current state,
computed and answered, stored nowhere (sliders, Grasshopper)."""

from __future__ import annotations

import contextlib
import json
from collections.abc import Iterator
from typing import TYPE_CHECKING, Literal, NamedTuple

from fastapi import APIRouter, Depends, Query, Response
from fastapi.concurrency import run_in_threadpool

from embank.schemas.maps import FramePayload
from embank.schemas.service import PreviewCreate, PreviewPublic, VolumesPublic
from embank.service.auth import Principal
from embank.service.errors import DOMAIN_ERRORS, DesignRejected, NotAcceptable
from embank.service.http.bodies import BodyRoute
from embank.service.http.context import Context, get_context, get_principal
from embank.service.http.export_budget import (
    Deadline,
    check_cost,
    child_memory_bytes,
    export_cost,
    plan_pairs,
)
from embank.service.http.export_child import exporter
from embank.service.http.maps_out import (
    DESIRED_FORMATS,
    MEDIA,
    content_of,
    encode_map,
    encode_parts,
    every_step,
)
from embank.service.http.routes.params import DesignId, SiteName
from embank.service.storage import queries, store
from embank.terrain.elevation_map import ElevationMap

if TYPE_CHECKING:
    from embank.design.result import RevisionResult

router = APIRouter(
    prefix="/v1/sites/{site}/designs/{design_id}", tags=["designs"], route_class=BodyRoute
)
PreviewFormat = Literal[
    "summary", "json", "tif", "npy", "landxml", "obj", "stl", "glb", "ply", "3dm", "compas", "png"
]


@router.post(
    "/preview",
    response_model=PreviewPublic,
    operation_id="preview_design",
    responses={200: {"content": content_of(DESIRED_FORMATS[1:])}},
)
async def preview_design(
    site: SiteName,
    design_id: DesignId,
    body: PreviewCreate,
    format: PreviewFormat = "json",
    step: int = Query(
        1,
        ge=1,
        le=1000,
        description="send every step-th cell of the desired map (a slider's quick look); "
        "the design is computed on every cell all the same",
    ),
    ctx: Context = Depends(get_context),
    who: Principal = Depends(get_principal),
):
    """The design with the overrides (or the given spec) on the site's latest survey: volumes,
    the balanced free value and the desired map (inline map JSON for json, with its part
    layer; none for summary, else the file with the summary in the X-Embank-Preview header);
    ``step`` > 1 sends every step-th cell of it. Nothing is stored."""
    who.require("read", site)
    return await run_in_threadpool(_preview, ctx, who, site, design_id, body, format, step)


def _preview(
    ctx: Context, who: Principal, site: str, design_id: int, body: PreviewCreate, fmt, step: int
):
    with previewed(
        ctx, who, site, fmt, step, design_id=design_id, spec=body.spec, overrides=body.overrides
    ) as computed:
        return _answer(ctx, site, design_id, fmt, step, computed)


def _answer(ctx: Context, site: str, design_id: int, fmt: str, step: int, computed: Previewed):
    """The preview's answer in fmt, made inside its budget."""
    result, original, current, survey_id, deadline, _ = computed
    desired, part = every_step(result.desired, result.part, step)
    summary = PreviewPublic(
        design_id=design_id,
        survey_id=survey_id,
        free_parameter=result.free_parameter,
        free_value=result.free_value,
        balanced=result.balanced,
        imbalance_m3=result.imbalance_m3,
        message=getattr(result, "message", ""),
        volumes=VolumesPublic(**result.volumes.as_dict()),
        step=step,
        desired_frame=FramePayload.from_domain(desired.frame),
    )
    if fmt in ("summary", "json"):
        text = summary.model_dump_json(exclude={"desired", "parts"})
        if fmt == "json":  # the map JSONs spliced in, not parsed and dumped again
            text = text[:-1] + ',"desired":' + encode_map(desired, "json").decode()
            if part is not None:
                text += ',"parts":' + encode_parts(part, desired.frame, "json").decode()
            text += "}"
        return Response(text, media_type="application/json")
    deadline.check(f"the {fmt} preview")
    if fmt in ("tif", "npy"):
        data = encode_map(desired, fmt)
    elif fmt == "png":
        data = ctx.engine.picture(
            "heights",
            original=original,
            desired=desired,
            current=current,
            design_line_xy=result.design_line_xy,
            part=part,
        )
    else:
        try:
            with ctx.db.read() as session:  # mesh files measure from the site's local origin
                origin = store.site_local_origin_m(store.get_site(session, site))
            data = _export(ctx, computed, fmt, desired, part, origin)
        except (ImportError, NotImplementedError) as exc:
            raise NotAcceptable(f"this representation is not available here: {exc}") from None
    header = json.dumps(
        json.loads(summary.model_dump_json(exclude={"desired", "parts"})), separators=(",", ":")
    )
    return Response(data, media_type=MEDIA[fmt], headers={"X-Embank-Preview": header})


def _export(ctx: Context, computed: Previewed, fmt: str, desired, part, origin) -> bytes:
    """The engine's export of the preview (a writer that holds the GIL in a child process)."""
    export = exporter(
        ctx.engine,
        ctx.settings.design_engine,
        fmt,
        memory_bytes=computed.child_memory_bytes,
        deadline=computed.deadline,
    )
    return export(fmt, desired, part, computed.result.design_line_xy, origin_m=origin)


class Previewed(NamedTuple):
    result: RevisionResult
    original: ElevationMap
    current: ElevationMap
    survey_id: int
    deadline: Deadline  # of the whole preview (export_timeout_s)
    child_memory_bytes: int  # of a writer's child process (service.http.export_child)


@contextlib.contextmanager
def previewed(
    ctx: Context,
    who: Principal,
    site: str,
    fmt: str,
    step: int = 1,
    *,
    design_id: int | None = None,
    spec: dict | None = None,
    overrides: dict | None = None,
    survey_id: int | None = None,
) -> Iterator[Previewed]:
    """A design computed and not stored, counted and run within the budget
    (service.http.export_budget) of fmt on every step-th cell; the caller makes its output
    inside.

    The spec is the given one, else the design's; overrides (dotted paths) apply on top. The
    current state is the site's fused state after survey survey_id (default the site's
    latest); the original is the state after the design's first survey (without a design:
    the current state itself).
    """
    deadline = Deadline(ctx.settings.export_timeout_s)
    with ctx.db.read() as session:  # the site's frame: a refusal reads no map
        frame = store.site_frame(store.get_site(session, site))
    check_cost(ctx.settings, who.role, export_cost(fmt, frame, step=step, compute=True))
    spec, original, current, survey_id = _inputs(ctx, site, design_id, spec, survey_id)
    spec = _parsed(ctx, spec, overrides)
    try:
        pairs, plans = plan_pairs(spec, original.frame)
    except DOMAIN_ERRORS as exc:
        raise DesignRejected(f"spec: {exc}") from None
    cost = export_cost(fmt, original.frame, step=step, compute=True, plan_pairs=pairs, plans=plans)
    check_cost(ctx.settings, who.role, cost)
    with ctx.budget.admit(ctx.settings, who.token_id, cost):
        try:
            result = ctx.engine.compute(spec, original, current)
        except DOMAIN_ERRORS as exc:
            raise DesignRejected(f"the design cannot be made: {exc}") from None
        deadline.check("the preview's design")
        memory = child_memory_bytes(ctx.settings, who.role, fmt)
        yield Previewed(result, original, current, survey_id, deadline, memory)


def _parsed(ctx: Context, spec: dict, overrides: dict | None) -> dict:
    """The spec with the overrides, checked by the engine's parse (DesignRejected if not)."""
    if overrides:
        from embank.design.overrides import spec_with_overrides

        try:
            spec = spec_with_overrides(spec, overrides)
        except DOMAIN_ERRORS as exc:
            raise DesignRejected(f"spec: {exc}") from None
    try:
        ctx.engine.parse(spec)
    except DOMAIN_ERRORS as exc:
        raise DesignRejected(f"spec: {exc}") from None
    return spec


def _inputs(
    ctx: Context, site: str, design_id: int | None, spec: dict | None, survey_id: int | None
) -> tuple[dict, ElevationMap, ElevationMap, int]:
    with ctx.db.read() as session:
        basis = queries.preview_basis(session, site, design_id, survey_id, ctx.db.state_caches())
    if spec is None:
        if basis.spec is None:
            raise DesignRejected("spec: give a spec or a design whose spec to use")
        spec = basis.spec
    return spec, basis.original, basis.current, basis.survey_id
