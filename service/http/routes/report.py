"""A revision's progress report to send: PDF, or the same content as one HTML page."""

from __future__ import annotations

from typing import Literal

from fastapi import APIRouter, Depends, Request, Response

from embank.service.auth import Principal
from embank.service.http.context import Context, get_context, get_principal
from embank.service.http.export_budget import check_cost, export_cost
from embank.service.http.file_twins import file_content
from embank.service.http.maps_out import MEDIA, content_disposition, negotiate
from embank.service.http.report_out import report_html, report_pdf
from embank.service.http.routes.params import DesignId, RevisionNumber, SiteName
from embank.service.pipeline.progress_report import progress_report
from embank.service.storage import store
from embank.service.storage.report_basis import report_basis

router = APIRouter(prefix="/v1/sites/{site}/designs/{design_id}", tags=["revisions"])
REPORT_FORMATS = ("pdf", "html")


@router.get(
    "/revisions/{number}/report",
    response_class=Response,
    responses={200: {"content": file_content(REPORT_FORMATS)}},
)
def get_report(
    site: SiteName,
    design_id: DesignId,
    number: RevisionNumber,
    request: Request,
    format: Literal["pdf", "html"] | None = None,
    ctx: Context = Depends(get_context),
    who: Principal = Depends(get_principal),
) -> Response:
    """The progress report of a revision (PDF by default, or HTML): the site, CRS, design,
    revision and dates; the volumes designed, moved and still to move; the error per part;
    the design checks; machine hours estimated from the machines' poses; the maps (current,
    desired, cut/fill still to move, error) with a scale bar and north; and the section.
    Its figures are the API's (service.pipeline.progress_report says how each is made)."""
    who.require("read", site)
    fmt = negotiate(format, request.headers.get("accept"), REPORT_FORMATS)
    with ctx.db.read() as session:
        site_row = store.get_site(session, site)
        design = store.get_design(session, site_row, design_id)
        revision = store.get_revision(session, design, number)
        facts, maps = report_basis(session, site_row, design, revision, ctx.db.state_caches())
    cost = export_cost("png", maps["desired"].frame)
    check_cost(ctx.settings, who.role, cost)
    with ctx.budget.admit(ctx.settings, who.token_id, cost):
        report = progress_report(facts, maps)
        section = _section_png(ctx, maps)
        data = (report_pdf if fmt == "pdf" else report_html)(report, section)
    headers = {
        "Cache-Control": "private, no-cache",  # the checks may follow the revision
        "Content-Disposition": content_disposition(f"{site}-d{design_id}-r{number}-report", fmt),
    }
    return Response(data, media_type=MEDIA[fmt], headers=headers)


def _section_png(ctx: Context, maps: dict) -> bytes | None:
    """The revision's section picture; None from an engine that draws none."""
    try:
        return ctx.engine.picture("section", **maps)
    except (ImportError, NotImplementedError):
        return None
