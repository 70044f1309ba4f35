"""The Hops components the service offers: what ``GET /hops/<name>`` describes (schemas.hops).

Geometry (points, curves, meshes, point clouds) is in the Grasshopper document's units
(service.http.hops_units); numbers keep the unit their name or description gives ([m],
[m3], [deg]).
"""

from __future__ import annotations

from embank.design.spec_fields import PARAMETERS
from embank.schemas.hops import HopsComponent, HopsParam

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


def section_input(name: str, *, slider: bool = True) -> HopsParam:
    """A section parameter with its spec range (design.spec_fields): a slider with the spec's
    default, or (slider=False) an optional input that, left unconnected, keeps the design's."""
    spec = PARAMETERS[SECTION[name]]
    return HopsParam(
        name,
        "Number",
        SECTION_DOC[name] if slider else f"{SECTION_DOC[name]}; unconnected: the design's",
        optional=True,
        default=spec.default if slider else None,
        minimum=spec.range.low,
        maximum=spec.range.high,
        default_is_hint=True,
    )


def design_input(description: str, *, optional: bool) -> HopsParam:
    if optional:
        return HopsParam("design", "Integer", description, optional=True, default=0)
    return HopsParam("design", "Integer", description)


LINE_POINTS = HopsParam(
    "points", "Point", "the design line's vertices (or a curve)", list=True, optional=True
)
LINE_CURVE = HopsParam(
    "curve",
    "Curve",
    "the design line as a curve (or points): a polyline gives its vertices, another curve is "
    "sampled every cell",
    optional=True,
)
SURVEY_ID = HopsParam(
    "survey", "Integer", "survey id (0: the site's latest)", optional=True, default=0
)
MESH_OUT = HopsParam("mesh", "Mesh", "the desired surface (site coordinates)")
VOLUME_OUTS = (
    HopsParam("cut", "Number", "cut volume [m3] (bank)"),
    HopsParam("fill", "Number", "fill volume [m3] (placed)"),
    HopsParam("free_value", "Number", "the balanced value of the free parameter"),
)
BALANCE_OUTS = (
    HopsParam("balanced", "Boolean", "whether cut and fill balance"),
    HopsParam("imbalance", "Number", "soil missing (+) or left over (-) [m3]"),
)
CHECKS_OUT = HopsParam("checks", "Text", "the design checks' headline (drains, ponds, faces)")
PART_OUTS = (
    HopsParam("parts", "Mesh", "one mesh per part, in the order of part_names", list=True),
    HopsParam("part_names", "Text", "swale, front_face, crest, back_face", list=True),
)


def new_line_inputs(unconnected: str) -> tuple[HopsParam, HopsParam]:
    """The optional points and curve of a design's new line (none: what unconnected says)."""
    return (
        HopsParam(
            "points",
            "Point",
            f"a new design line's vertices (none: {unconnected})",
            list=True,
            optional=True,
        ),
        HopsParam("curve", "Curve", f"a new design line (none: {unconnected})", optional=True),
    )


SURVEY_OUTS = (
    HopsParam("survey", "Integer", "the new survey's id"),
    HopsParam("valid_share", "Number", "share of the site's cells with a height"),
    HopsParam("jobs", "Integer", "the revision jobs it queued", list=True),
)


def source_input(default: str) -> HopsParam:
    return HopsParam("source", "Text", "drone, excavator or manual", optional=True, default=default)


DESIGNED_OUTS = (MESH_OUT, *VOLUME_OUTS, *BALANCE_OUTS, CHECKS_OUT, *PART_OUTS)

COMPONENTS = {
    c.uri: c
    for c in (
        HopsComponent(
            uri="/hops/site",
            name="Site",
            nickname="Site",
            description="The site to design on: its grid (origin, cell size, rows, columns), "
            "its boundary, the ground as a mesh (the fused surveys) and its designs.",
            inputs=(TOKEN, SITE, STEP),
            outputs=(
                HopsParam("origin", "Point", "the lower-left corner of cell (0, 0)"),
                HopsParam("resolution", "Number", "the cell size [m]"),
                HopsParam("rows", "Integer", "cells along y"),
                HopsParam("cols", "Integer", "cells along x"),
                HopsParam("boundary", "Curve", "the site's rectangle (a closed polyline)"),
                HopsParam("ground", "Mesh", "the site's current ground (its fused surveys)"),
                HopsParam("designs", "Integer", "the active designs' ids", list=True),
                HopsParam("design_names", "Text", "their names, in the same order", list=True),
            ),
        ),
        HopsComponent(
            uri="/hops/survey",
            name="Survey",
            nickname="Survey",
            description="A survey from Rhino: meshes (their vertices) or point clouds, in site "
            "coordinates, gridded on the site's frame like a LAS upload and stored; every "
            "active design gets a new revision. Takes millions of points (its own body limit, "
            "decoded in the service's decode workers).",
            inputs=(
                TOKEN,
                SITE,
                HopsParam(
                    "geometry", "Geometry", "meshes or point clouds of the ground", list=True
                ),
                source_input("drone"),
            ),
            outputs=SURVEY_OUTS,
        ),
        HopsComponent(
            uri="/hops/upload_survey",
            name="Upload survey",
            nickname="Points",
            description="Points (a scan, a few thousand points) gridded on the site's frame "
            "and stored as a survey; every active design gets a new revision. For millions "
            "of points, meshes or clouds, use Survey.",
            inputs=(
                TOKEN,
                SITE,
                HopsParam("points", "Point", "surveyed points, site coordinates", list=True),
                source_input("manual"),
            ),
            outputs=SURVEY_OUTS,
        ),
        HopsComponent(
            uri="/hops/embankment",
            name="Embankment",
            nickname="Embank",
            description="A balanced embankment on the site's survey: the design line and the "
            "section parameters in; the desired mesh, one mesh per part, cut, fill, whether "
            "it balances, the imbalance, the free value and the checks' headline out. "
            "Computed and not stored.",
            inputs=(
                TOKEN,
                SITE,
                LINE_POINTS,
                LINE_CURVE,
                design_input(
                    "a design whose spec to start from (0: the example spec)", optional=True
                ),
                SURVEY_ID,
                *(section_input(name) for name in SECTION),
                STEP,
            ),
            outputs=DESIGNED_OUTS,
        ),
        HopsComponent(
            uri="/hops/preview",
            name="Preview",
            nickname="Preview",
            description="A stored design with changes (its section parameters, a new line), "
            "computed on the site's survey and not stored: the same outputs as Embankment, and "
            "the change of cut and fill against the design's latest revision.",
            inputs=(
                TOKEN,
                SITE,
                design_input("the design's id", optional=False),
                *new_line_inputs("the design's"),
                SURVEY_ID,
                *(section_input(name, slider=False) for name in SECTION),
                STEP,
            ),
            outputs=(
                *DESIGNED_OUTS,
                HopsParam("cut_change", "Number", "cut minus the latest revision's [m3]"),
                HopsParam("fill_change", "Number", "fill minus the latest revision's [m3]"),
            ),
        ),
        HopsComponent(
            uri="/hops/save_spec",
            name="Save as spec revision",
            nickname="Save",
            description="Store the changes (section parameters, a new line) as the design's "
            "spec: its next revision is computed with them (as PATCH .../designs/{id} with "
            "overrides). Changing a locked part once building has started needs confirm.",
            inputs=(
                TOKEN,
                SITE,
                design_input("the design's id", optional=False),
                *new_line_inputs("keep the line"),
                *(section_input(name, slider=False) for name in SECTION),
                HopsParam(
                    "confirm",
                    "Boolean",
                    "confirm a change of a locked part once building has started",
                    optional=True,
                    default=False,
                ),
            ),
            outputs=(
                HopsParam("design", "Integer", "the design's id"),
                HopsParam("latest_revision", "Integer", "its latest revision's number"),
                HopsParam("state", "Text", "the design's state"),
            ),
        ),
        HopsComponent(
            uri="/hops/latest_revision",
            name="Latest revision",
            nickname="Revision",
            description="The newest revision of a design: desired mesh, design line, volumes.",
            inputs=(TOKEN, SITE, design_input("the design's id", optional=False), STEP),
            outputs=(
                HopsParam("number", "Integer", "the revision's number"),
                MESH_OUT,
                HopsParam("line", "Curve", "the design line (a polyline on the surface)"),
                *VOLUME_OUTS,
                HopsParam("balanced", "Boolean", "whether cut and fill balance"),
            ),
        ),
        HopsComponent(
            uri="/hops/checks",
            name="Checks",
            nickname="Checks",
            description="The design checks of a revision (docs/design.md, Design checks): does "
            "the swale drain and carry the design storm, where water ponds, do the faces "
            "stand; one sentence per finding.",
            inputs=(
                TOKEN,
                SITE,
                design_input("the design's id", optional=False),
                HopsParam(
                    "revision",
                    "Integer",
                    "the revision's number (0: the latest)",
                    optional=True,
                    default=0,
                ),  # fmt: skip
            ),
            outputs=(
                HopsParam("number", "Integer", "the revision's number"),
                HopsParam("state", "Text", "pending, done or failed"),
                CHECKS_OUT,
                HopsParam("drains", "Boolean", "the swale drains (none: no swale)"),
                HopsParam("ponds", "Integer", "ponds on the design"),
                HopsParam("messages", "Text", "one sentence per finding", list=True),
            ),
        ),
    )
}
