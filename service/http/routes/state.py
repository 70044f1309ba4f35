"""The site's fused state (service.pipeline.site_state): its heights and the provenance of each cell."""

from __future__ import annotations

import base64
import io
from typing import Literal

import numpy as np
from fastapi import APIRouter, Depends, Request, Response
from sqlalchemy import select

from embank.schemas.maps import FramePayload
from embank.schemas.service import StateProvenancePublic, StateSurvey
from embank.service.auth import Principal
from embank.service.errors import NotFound
from embank.service.http.context import Context, get_context, get_principal
from embank.service.http.maps_out import (
    MEDIA,
    content_disposition,
    content_of,
    encode_map,
    negotiate,
)
from embank.service.http.routes.params import SiteName
from embank.service.http.views import aware
from embank.service.pipeline.site_state import NEVER_KNOWN, FusedState
from embank.service.storage import models, store

router = APIRouter(prefix="/v1/sites/{site}/state", tags=["state"])


def _state(ctx: Context, site: str) -> tuple[models.Site, models.Survey, FusedState, dict]:
    with ctx.db.read() as session:
        row = store.get_site(session, site)
        latest, state = store.current_state(session, row, ctx.db.states)
        if latest is None or state is None:
            raise NotFound(f"site {site!r} has no survey yet, so no state")
        ids = [int(i) for i in np.unique(state.survey_id) if i != NEVER_KNOWN]
        surveys = {
            s.id: s
            for s in session.execute(
                select(models.Survey).where(models.Survey.id.in_(ids))
            ).scalars()
        }
        return row, latest, state, surveys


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
    _, latest, state, _ = _state(ctx, site)
    return Response(
        encode_map(state.elevation, fmt),
        media_type=MEDIA[fmt],
        headers={
            "X-Latest-Survey-Id": str(latest.id),
            "Content-Disposition": content_disposition(f"{site}-state{latest.id}", fmt),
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
    row, latest, state, surveys = _state(ctx, site)
    ids = np.ascontiguousarray(state.survey_id, dtype="<i4")
    if fmt == "npy":
        out = io.BytesIO()
        np.save(out, ids, allow_pickle=False)
        return Response(
            out.getvalue(),
            media_type=MEDIA["npy"],
            headers={
                "X-Latest-Survey-Id": str(latest.id),
                "Content-Disposition": content_disposition(
                    f"{site}-state{latest.id}-provenance", "npy"
                ),
            },
        )
    counts = dict(zip(*np.unique(ids, return_counts=True), strict=True))
    return StateProvenancePublic(
        site=row.name,
        latest_survey_id=latest.id,
        frame=FramePayload.from_domain(store.site_frame(row)),
        survey_id_b64=base64.b64encode(ids.tobytes()).decode(),
        surveys=[
            StateSurvey(
                survey_id=s.id,
                source=s.source,
                taken_at=aware(s.taken_at),
                cells=int(counts[s.id]),
            )
            for s in sorted(surveys.values(), key=lambda s: s.id)
        ],
    )
