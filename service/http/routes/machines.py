"""A site's machines: each gets its design's revisions on its own ROS namespace."""

from __future__ import annotations

from fastapi import APIRouter, Depends, Path, Query, Response
from fastapi.responses import JSONResponse

from embank.schemas.machines import (
    MACHINE_NAME_PATTERN,
    MachineCreate,
    MachinePublic,
    PoseCreate,
    PoseHeld,
    PosePublic,
)
from embank.service.auth import Principal
from embank.service.http.bodies import BodyRoute
from embank.service.http.context import Context, get_context, get_principal
from embank.service.http.routes.params import SiteName
from embank.service.pipeline.revisions import after_commit
from embank.service.ros import machines
from embank.service.storage import store

router = APIRouter(prefix="/v1/sites/{site}/machines", tags=["machines"], route_class=BodyRoute)
MachineName = Path(pattern=MACHINE_NAME_PATTERN, description="machine name")


@router.post("", status_code=201, response_model=MachinePublic)
def post_machine(
    site: SiteName,
    body: MachineCreate,
    response: Response,
    ctx: Context = Depends(get_context),
    who: Principal = Depends(get_principal),
) -> MachinePublic:
    """Name a machine of the site, its ROS namespace and version, and the design it builds.

    With a rosbridge configured its link starts at once and sends the design's newest
    revision on ``<ros_namespace>/design/desired_elevation_map`` and ``.../design/path``.
    """
    who.require("write_design", site)
    with ctx.db.write() as session:
        site_row = store.get_site(session, site)
        machine = machines.add_machine(session, site_row, body)
        public = machines.machine_public(machine, site_row)
    links = getattr(ctx.ros_link, "machines", None)
    if links is not None:  # the machine is stored: a link that fails to start is logged

        def start_link() -> None:
            with ctx.db.read() as session:
                row = machines.get_machine(session, store.get_site(session, site), public.name)
                links.add(row, site)

        after_commit(start_link)
    response.headers["Location"] = f"/v1/sites/{site}/machines/{public.name}"
    return public


@router.get("", response_model=list[MachinePublic])
def list_machines(
    site: SiteName, ctx: Context = Depends(get_context), who: Principal = Depends(get_principal)
) -> list[MachinePublic]:
    """The site's machines, oldest first."""
    who.require("read", site)
    with ctx.db.read() as session:
        site_row = store.get_site(session, site)
        return [
            machines.machine_public(m, site_row, ctx.machine_input.refusals(m.id))
            for m in machines.list_machines(session, site_row)
        ]


@router.get("/{name}/surveys", response_model=list[int])
def machine_surveys(
    site: SiteName,
    name: str = MachineName,
    ctx: Context = Depends(get_context),
    who: Principal = Depends(get_principal),
) -> list[int]:
    """Ids of the surveys this machine sent over ROS (each also listed under /surveys)."""
    who.require("read", site)
    with ctx.db.read() as session:
        site_row = store.get_site(session, site)
        return machines.machine_survey_ids(session, machines.get_machine(session, site_row, name))


@router.post(
    "/{name}/poses",
    status_code=201,
    response_model=PosePublic,
    responses={202: {"model": PoseHeld, "description": "over the machine's pose rate: held"}},
)
def post_pose(
    site: SiteName,
    body: PoseCreate,
    name: str = MachineName,
    ctx: Context = Depends(get_context),
    who: Principal = Depends(get_principal),
) -> PosePublic | JSONResponse:
    """Where the machine stands now (its worker reports it); stored in order and sent to
    the site's event stream as a ``pose`` event.

    At most ``machine_pose_hz`` poses of a machine are stored a second (over ROS and HTTP
    together, a second's worth at once): one over the rate gets 202 and is held, stored
    when the rate allows unless a newer one replaces it (then counted as ``pose_rate`` in
    the machine's ``input``)."""
    who.require("upload_survey", site)
    with ctx.db.read() as session:
        site_row = store.get_site(session, site)
        machine_id = machines.get_machine(session, site_row, name).id
        machines.check_pose_on_site(site_row, body)
    gate = ctx.machine_input.gate(machine_id, site)
    stored = gate.offer(body, lambda b: machines.store_pose(ctx.db, machine_id, b))
    if stored is not None:
        return stored
    held = PoseHeld(
        machine=name,
        store_within_s=round(gate.wait_s(), 3),
        detail=f"over {gate.rate_hz:g} poses a second: held, stored unless a newer one comes",
    )
    return JSONResponse(held.model_dump(), status_code=202)


@router.get("/{name}/poses", response_model=list[PosePublic])
def list_poses(
    site: SiteName,
    name: str = MachineName,
    after: int = Query(default=0, ge=0, le=2**62, description="only poses with a larger id"),
    limit: int = Query(default=1000, ge=1, le=10_000, description="the newest this many"),
    ctx: Context = Depends(get_context),
    who: Principal = Depends(get_principal),
) -> list[PosePublic]:
    """Where the machine has been: its newest poses (after ``after``), oldest first."""
    who.require("read", site)
    with ctx.db.read() as session:
        site_row = store.get_site(session, site)
        machine = machines.get_machine(session, site_row, name)
        return machines.machine_poses(session, machine, after=after, limit=limit)
