"""The driving path of a revision: where the machine drives to build it (fabrication)."""

from __future__ import annotations

from fastapi import APIRouter, Depends

from embank.schemas.machines import DrivingPathPublic
from embank.service.auth import Principal
from embank.service.http.context import Context, get_context, get_principal
from embank.service.http.routes.params import DesignId, RevisionNumber, SiteName
from embank.service.ros import machines
from embank.service.storage import store

router = APIRouter(prefix="/v1/sites/{site}/designs/{design_id}", tags=["revisions"])


@router.get("/revisions/{number}/driving-path", response_model=DrivingPathPublic)
def get_driving_path(
    site: SiteName,
    design_id: DesignId,
    number: RevisionNumber,
    ctx: Context = Depends(get_context),
    who: Principal = Depends(get_principal),
) -> DrivingPathPublic:
    """The path the machine drives for this revision: the nearest offset of the design line
    that keeps its clearance from the design with every worked cell (swale, front face)
    in the arm's reach, as the excavator worker plans it (paper Sect. 3, Fig. 9)."""
    who.require("read", site)
    with ctx.db.read() as session:
        site_row = store.get_site(session, site)
        design = store.get_design(session, site_row, design_id)
        return machines.driving_path_public(session, site_row, design, number)
