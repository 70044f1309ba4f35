"""The spec each revision was computed with, and what changed between two revisions."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Depends, Query

from embank.schemas.service import SpecChange, SpecDiffPublic
from embank.schemas.spec_bounds import SectionParameter, section_parameters
from embank.service.auth import Principal
from embank.service.errors import NotFound
from embank.service.http.context import Context, get_context, get_principal
from embank.service.http.routes.params import DesignId, RevisionNumber, SiteName
from embank.service.storage import queries
from embank.terrain.part_colours import part_colours_hex

router = APIRouter(prefix="/v1/sites/{site}/designs/{design_id}", tags=["revisions"])
bounds_router = APIRouter(prefix="/v1/spec", tags=["designs"])


@bounds_router.get("/section-parameters", response_model=list[SectionParameter])
def get_section_parameters(who: Principal = Depends(get_principal)) -> list[SectionParameter]:
    """The section's numeric parameters (swale, front face, crest, back face) with the
    bounds the spec schema gives them: the ranges of the site page's sliders."""
    who.require("read")
    return section_parameters()


@bounds_router.get("/part-colours", response_model=dict[str, str])
def get_part_colours(who: Principal = Depends(get_principal)) -> dict[str, str]:
    """{part key: "#rrggbb"} of every part (outside included): the colours of the section
    PNG, the .3dm layers and the GLB materials (terrain.part_colours), for the site page."""
    who.require("read")
    return part_colours_hex()


@router.get("/revisions/{number}/spec", response_model=dict[str, Any])
def get_revision_spec(
    site: SiteName,
    design_id: DesignId,
    number: RevisionNumber,
    ctx: Context = Depends(get_context),
    who: Principal = Depends(get_principal),
) -> dict[str, Any]:
    """The spec the revision was computed with (schemas/design_spec.schema.json)."""
    who.require("read", site)
    with ctx.db.read() as session:
        return queries.revision_spec(session, site, design_id, number)


@router.get("/revisions/{number}/spec/diff", response_model=SpecDiffPublic)
def get_revision_spec_diff(
    site: SiteName,
    design_id: DesignId,
    number: RevisionNumber,
    against: int | None = Query(
        default=None, ge=1, le=2**31 - 1, description="the other revision (default number - 1)"
    ),
    ctx: Context = Depends(get_context),
    who: Principal = Depends(get_principal),
) -> SpecDiffPublic:
    """What changed in the spec from revision `against` to revision `number`, by dotted path."""
    from embank.design.overrides import spec_changes

    who.require("read", site)
    other = against if against is not None else number - 1
    if other < 1:
        raise NotFound(f"revision {number} is the first: give ?against= another revision")
    with ctx.db.read() as session:
        before = queries.revision_spec(session, site, design_id, other)
        after = queries.revision_spec(session, site, design_id, number)
    return SpecDiffPublic(
        design_id=design_id,
        from_number=other,
        to_number=number,
        changes=[SpecChange(path=p, before=a, after=b) for p, a, b in spec_changes(before, after)],
    )
