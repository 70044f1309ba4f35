"""The site's fused state (service.pipeline.site_state): its heights and the provenance of each cell."""

from __future__ import annotations

import base64
import io
from typing import Literal

import numpy as np
from fastapi import APIRouter, Depends, Request, Response

from embank.schemas.maps import FramePayload
from embank.schemas.service import StateProvenancePublic
from embank.service.auth import Principal
from embank.service.http.context import Context, get_context, get_principal
from embank.service.http.maps_out import (
    MEDIA,
    content_disposition,
    content_of,
    encode_map,
    negotiate,
)
from embank.service.http.routes.params import SiteName
from embank.service.http.views import state_survey
from embank.service.storage import queries
from embank.service.storage.queries import SiteState

router = APIRouter(prefix="/v1/sites/{site}/state", tags=["state"])


def _state(ctx: Context, site: str) -> SiteState:
    with ctx.db.read() as session:
        return queries.site_state(session, site, ctx.db.states)


@router.get(
    "",
    response_class=Response,
    responses={200: {"content": content_of(("json", "tif", "npy"))}},
)
def get_state(
    site: SiteName,
    request: Request,
    format: Literal["json", "tif", "tiff", "npy"] | None = None,
    ctx: Context = Depends(get_context),
    who: Principal = Depends(get_principal),
) -> Response:
    """The site's fused state: the newest known height of every cell (NaN: never known)."""
    who.require("read", site)
    fmt = negotiate(format, request.headers.get("accept"), ("json", "tif", "npy"))
    current = _state(ctx, site)
    latest_id = current.latest_survey_id
    return Response(
        encode_map(current.state.elevation, fmt),
        media_type=MEDIA[fmt],
        headers={
            "X-Latest-Survey-Id": str(latest_id),
            "Content-Disposition": content_disposition(f"{site}-state{latest_id}", fmt),
        },
    )


@router.get(
    "/provenance",
    response_model=StateProvenancePublic,
    responses={200: {"content": content_of(("npy",))}},
)
def get_provenance(
    site: SiteName,
    request: Request,
    format: Literal["json", "npy"] | None = None,
    ctx: Context = Depends(get_context),
    who: Principal = Depends(get_principal),
):
    """Which survey set each cell of the state, and when: NPY of int32 survey ids, or JSON
    with the ids (base64) and the surveys (source, taken_at, cells)."""
    who.require("read", site)
    fmt = negotiate(format, request.headers.get("accept"), ("json", "npy"))
    current = _state(ctx, site)
    latest_id = current.latest_survey_id
    ids = np.ascontiguousarray(current.state.survey_id, dtype="<i4")
    if fmt == "npy":
        out = io.BytesIO()
        np.save(out, ids, allow_pickle=False)
        return Response(
            out.getvalue(),
            media_type=MEDIA["npy"],
            headers={
                "X-Latest-Survey-Id": str(latest_id),
                "Content-Disposition": content_disposition(
                    f"{site}-state{latest_id}-provenance", "npy"
                ),
            },
        )
    values, cells = np.unique(ids, return_counts=True)
    counts = {int(v): int(n) for v, n in zip(values, cells, strict=True)}
    return StateProvenancePublic(
        site=current.site_name,
        latest_survey_id=latest_id,
        frame=FramePayload.from_domain(current.frame),
        survey_id_b64=base64.b64encode(ids.tobytes()).decode(),
        surveys=[state_survey(s, counts) for s in current.surveys],
    )
