"""Sites and tokens."""

from __future__ import annotations

from fastapi import APIRouter, Depends, Path, Response

from embank.design.georef import checked_local_origin
from embank.schemas.service import (
    MAX_ID,
    LocalOrigin,
    SiteCreate,
    SitePatch,
    SitePublic,
    TokenCreate,
    TokenListed,
    TokenPublic,
    TokenSelf,
)
from embank.service import auth
from embank.service.auth import ALL_SITES, Principal, create_token
from embank.service.errors import NotFound, Unprocessable
from embank.service.http.bodies import BodyRoute
from embank.service.http.context import Context, get_context, get_principal
from embank.service.http.routes.params import SiteName
from embank.service.http.views import site_public
from embank.service.pipeline.revisions import after_commit
from embank.service.storage import queries, store
from embank.terrain.frame import FrameError

router = APIRouter(prefix="/v1", tags=["sites"], route_class=BodyRoute)


@router.post("/tokens", status_code=201, response_model=TokenPublic, tags=["auth"])
def post_token(
    body: TokenCreate, ctx: Context = Depends(get_context), who: Principal = Depends(get_principal)
) -> TokenPublic:
    """Create a token (admin only; a scoped admin only within its own sites, never '*');
    its secret is in this response and nowhere else."""
    who.require_manage(body.sites)
    token_id, secret = create_token(ctx.db, role=body.role, sites=body.sites, label=body.label)
    return TokenPublic(
        id=token_id, role=body.role, sites=body.sites, label=body.label, token=secret
    )


@router.get("/tokens/me", response_model=TokenSelf, tags=["auth"])
def get_own_token(who: Principal = Depends(get_principal)) -> TokenSelf:
    """The caller's own role and sites (any role): the web page hides what the role may not do."""
    return TokenSelf(id=who.token_id, role=who.role, sites=list(who.sites))


@router.delete("/tokens/{token_id}", status_code=204, tags=["auth"])
def revoke_token(
    token_id: int = Path(ge=1, le=MAX_ID),
    ctx: Context = Depends(get_context),
    who: Principal = Depends(get_principal),
) -> Response:
    """Revoke a token (admin only; a scoped admin only tokens within its own sites); every
    process stops accepting it within token_cache_s."""
    who.require("admin")
    if auth.revoke_token(ctx.db, token_id, allowed=who.require_manage) is None:
        raise NotFound(f"token {token_id} does not exist")
    return Response(status_code=204)


@router.get("/tokens", response_model=list[TokenListed], tags=["auth"])
def list_tokens(
    ctx: Context = Depends(get_context), who: Principal = Depends(get_principal)
) -> list[TokenListed]:
    """The tokens this admin may manage (a scoped admin: those within its sites), no secrets."""
    who.require("admin")
    return [
        TokenListed(
            id=t.id,
            role=t.role,
            sites=list(t.sites),
            label=t.label,
            revoked=t.revoked,
            created_at=t.created_at,
        )
        for t in auth.list_tokens(ctx.db)
        if who.may_manage(t.sites)
    ]


@router.get("/sites", response_model=list[SitePublic])
def list_sites(
    ctx: Context = Depends(get_context), who: Principal = Depends(get_principal)
) -> list[SitePublic]:
    who.require("read")
    with ctx.db.read() as session:
        sites = [
            site_public(site, survey_count=count, latest_survey_id=latest)
            for site, count, latest in queries.sites_with_surveys(session)
        ]
    return [s for s in sites if who.may_see(s.name)]


@router.post("/sites", status_code=201, response_model=SitePublic)
def post_site(
    body: SiteCreate, ctx: Context = Depends(get_context), who: Principal = Depends(get_principal)
) -> SitePublic:
    """Create a site on a frame (the grid every survey of the site is put on)."""
    who.require("create_site", body.name)
    if body.name == ALL_SITES:
        raise Unprocessable("name '*' is reserved")
    try:
        frame = body.frame.to_domain()
    except FrameError as exc:
        raise Unprocessable(f"frame: {exc}") from None
    if frame.cell_count > ctx.settings.max_cells:
        raise Unprocessable(
            f"frame: {frame.rows} x {frame.cols} = {frame.cell_count:,} cells exceeds the limit of {ctx.settings.max_cells:,}"
        )
    if frame.crs is not None:
        _check_crs(frame.crs)
    origin = None if body.local_origin is None else _checked_origin(body.local_origin, frame.crs)
    with ctx.db.write() as session:
        row = store.add_site(
            session, body.name, frame, description=body.description, local_origin_m=origin
        )
        row.height_margin_m = body.height_margin_m
        public = site_public(row, survey_count=0, latest_survey_id=None)  # before the commit
    after_commit(lambda: _refresh_ros(ctx, body.name))
    return public


@router.patch("/sites/{site}", response_model=SitePublic)
def patch_site(
    site: SiteName,
    body: SitePatch,
    ctx: Context = Depends(get_context),
    who: Principal = Depends(get_principal),
) -> SitePublic:
    """Set the site's local origin (admin, designer; null: back to the default): its ROS
    links move their frames to it and publish /tf_static again, local mesh files follow.
    height_margin_m bounds later surveys' heights (terrain.plausibility); a field left out
    stays as it is."""
    who.require("create_site", site)
    with ctx.db.write() as session:
        row = store.get_site(session, site)
        origin = body.local_origin
        if "local_origin" in body.model_fields_set:
            store.set_site_local_origin(
                row, None if origin is None else _checked_origin(origin, row.crs)
            )
        if "height_margin_m" in body.model_fields_set:
            row.height_margin_m = body.height_margin_m
        session.flush()
        count, latest = queries.survey_stats(session, row)
        public = site_public(row, survey_count=count, latest_survey_id=latest)
    after_commit(lambda: _refresh_ros(ctx, site))
    return public


def _checked_origin(origin: LocalOrigin, crs: str | None) -> tuple[float, float, float]:
    try:
        return checked_local_origin(origin.as_tuple(), crs)
    except ValueError as exc:
        raise Unprocessable(str(exc)) from None


def _refresh_ros(ctx: Context, site: str) -> None:
    """The ROS links of the site take its frames as stored now (service.ros.links)."""
    if ctx.ros_link is not None:
        ctx.ros_link.refresh_site(site)


@router.get("/sites/{site}", response_model=SitePublic)
def get_site(
    site: SiteName, ctx: Context = Depends(get_context), who: Principal = Depends(get_principal)
) -> SitePublic:
    who.require("read", site)
    with ctx.db.read() as session:
        row = store.get_site(session, site)
        count, latest = queries.survey_stats(session, row)
        return site_public(row, survey_count=count, latest_survey_id=latest)


def _check_crs(crs: str) -> None:
    from pyproj import CRS
    from pyproj.exceptions import CRSError

    try:
        CRS.from_user_input(crs)
    except CRSError as exc:
        raise Unprocessable(
            f"frame.crs {crs[:40]!r} is not a CRS pyproj understands: {str(exc).splitlines()[0]}"
        ) from None
