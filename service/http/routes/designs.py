"""Designs: create (with revision 1 when the site has a survey), list, read, archive."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from fastapi import APIRouter, Body, Depends, Query, Response
from fastapi.exceptions import RequestValidationError
from pydantic import ValidationError

from embank.schemas.service import DesignCreate, DesignPatch, DesignPublic
from embank.service.auth import Principal
from embank.service.errors import DOMAIN_ERRORS, Conflict, DesignRejected
from embank.service.http.bodies import BodyRoute
from embank.service.http.context import Context, get_context, get_principal
from embank.service.http.routes.params import DesignId, SiteName
from embank.service.http.views import design_public
from embank.service.pipeline.engine import spec_summary
from embank.service.pipeline.revisions import after_commit
from embank.service.storage import queries, store
from embank.service.storage.event_payloads import SpecEvent

router = APIRouter(prefix="/v1/sites/{site}/designs", tags=["designs"], route_class=BodyRoute)


CREATE_BODY = {
    "required": True,
    "content": {
        "application/json": {
            "schema": {
                "oneOf": [
                    {"$ref": "#/components/schemas/DesignCreate"},
                    {"$ref": "#/components/schemas/DesignSpec"},
                ]
            }
        }
    },
}


@router.post(
    "", status_code=201, response_model=DesignPublic, openapi_extra={"requestBody": CREATE_BODY}
)
def post_design(
    site: SiteName,
    document: Annotated[dict[str, Any], Body(include_in_schema=False)],
    response: Response,
    name: str | None = Query(
        default=None, min_length=1, max_length=200, description="for a bare spec without a name"
    ),
    ctx: Context = Depends(get_context),
    who: Principal = Depends(get_principal),
) -> DesignPublic:
    """Create a design from {name, spec} or a bare spec (its "name", or ?name=); with a survey
    on the site its revision 1 is made at once, through the job path."""
    who.require("write_design", site)
    body = design_create(document, name)
    public = ctx.pipeline.create_design(
        site,
        body.name,
        body.spec,
        present=lambda session, design: design_public(design, store.get_site(session, site)),
    )
    response.headers["Location"] = f"/v1/sites/{site}/designs/{public.id}"
    return public


def design_create(document: dict, name: str | None) -> DesignCreate:
    """{name, spec} as it is, or a bare spec wrapped with its own name (or ?name=)."""
    if "spec" not in document:
        spec_name = document.get("name")
        name = name or (spec_name if isinstance(spec_name, str) else None)
        if name is None:
            raise RequestValidationError(
                [
                    {
                        "loc": ("body", "name"),
                        "msg": "a bare spec needs a string 'name' or the query ?name=",
                        "type": "missing",
                    }
                ]
            )
        document = {"name": name, "spec": document}
    try:
        return DesignCreate.model_validate(document)
    except ValidationError as exc:
        raise RequestValidationError(
            [{**e, "loc": ("body", *e["loc"])} for e in exc.errors(include_url=False)]
        ) from None


@router.get("", response_model=list[DesignPublic])
def list_designs(
    site: SiteName,
    state: Literal["active", "archived", "failed"] | None = None,
    ctx: Context = Depends(get_context),
    who: Principal = Depends(get_principal),
) -> list[DesignPublic]:
    who.require("read", site)
    with ctx.db.read() as session:
        site_row = store.get_site(session, site)
        return [
            design_public(d, site_row) for d in queries.designs_of(session, site_row, state=state)
        ]


@router.get("/{design_id}", response_model=DesignPublic)
def get_design(
    site: SiteName,
    design_id: DesignId,
    ctx: Context = Depends(get_context),
    who: Principal = Depends(get_principal),
) -> DesignPublic:
    who.require("read", site)
    with ctx.db.read() as session:
        site_row = store.get_site(session, site)
        return design_public(store.get_design(session, site_row, design_id), site_row)


@router.patch("/{design_id}", response_model=DesignPublic)
def patch_design(
    site: SiteName,
    design_id: DesignId,
    body: DesignPatch,
    ctx: Context = Depends(get_context),
    who: Principal = Depends(get_principal),
) -> DesignPublic:
    """Archive or re-activate a design, rename it, or change its spec (a whole spec or
    overrides by dotted path): the next revision is computed with it, cause "spec". Once
    building has started (a revision from a later survey), changing a locked part or the
    line needs confirm_locked_change, and the change is recorded as a "spec" event."""
    who.require("write_design", site)
    if body.spec is not None and body.overrides is not None:
        raise DesignRejected("give either spec or overrides, not both")
    with ctx.db.write() as session:
        site_row = store.get_site(session, site)
        design = store.get_design(session, site_row, design_id, for_update=True)
        if body.state is not None and queries.design_facts(design).state == "failed":
            raise Conflict(
                "the design failed: its first revision could not be made (see its "
                "job_failed event); create a new design instead"
            )
        change = None
        if body.spec is not None or body.overrides is not None:
            change = _spec_change(ctx, session, site, design, body)
        if change is None:  # name and state alone: this one transaction
            store.rename_design(design, name=body.name, state=body.state)
            public = design_public(design, site_row)
    if change is None:
        after_commit(ctx.hub.poke)
        return public
    spec, record = change
    answer: list[DesignPublic] = []

    def finish(session, site_row, design) -> None:
        """Name, state and the spec event, committed with the spec (or its queued job)."""
        store.rename_design(design, name=body.name, state=body.state)
        store.record_event(session, site_row, record)
        answer.append(design_public(design, site_row))

    outcome = ctx.pipeline.accept_spec(site, design_id, spec, finish=finish)
    if outcome.kind == "refused":
        raise DesignRejected(outcome.reason or "the design cannot be made with this spec")
    after_commit(ctx.hub.poke)
    return answer[0]


def _spec_change(
    ctx: Context, session, site: str, design, body: DesignPatch
) -> tuple[dict, SpecEvent] | None:
    """The new spec and the record of its change, or None when nothing changes. Refuses an
    invalid spec, and a change of a locked part or the line once building has started unless
    it is confirmed."""
    from embank.design.overrides import spec_changes, spec_with_overrides, touches_parts

    current = queries.design_facts(design)
    try:
        spec = (
            body.spec
            if body.spec is not None
            else spec_with_overrides(current.spec, body.overrides or {})
        )
        summary = ctx.engine.parse(spec)
    except DOMAIN_ERRORS as exc:
        raise DesignRejected(f"spec: {exc}") from None
    changes = spec_changes(current.spec, spec)
    if not changes:
        return None
    paths = [path for path, _, _ in changes]
    locked = spec_summary(current.spec)["locked_parts"] + summary.get("locked_parts", [])
    touched = touches_parts(paths, sorted(set(locked)))
    started = queries.building_started(session, design)
    if touched and started and not body.confirm_locked_change:
        raise Conflict(
            f"building has started: {', '.join(touched)} change a locked part "
            f"({', '.join(sorted(set(locked)))}) or the line; send confirm_locked_change: true"
        )
    record = SpecEvent(
        site=site,
        design_id=current.id,
        changed=tuple(paths),
        locked_changed=tuple(touched) if started else (),
        confirmed=bool(body.confirm_locked_change),
    )
    return spec, record
