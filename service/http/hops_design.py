"""The Hops components that design: Embankment (from a line), Preview (a stored design with
changes), Save as spec revision, and Checks (of a stored revision). Computed as the REST
preview (routes.preview.previewed) and PATCH of a design (routes.designs.patch_design) are:
one rule for both ways in."""

from __future__ import annotations

import json
from typing import Any

from embank.schemas.hops import HopsInputError, item
from embank.schemas.service import DesignPatch
from embank.service.errors import DOMAIN_ERRORS, DesignRejected
from embank.service.http.context import Context
from embank.service.http.hops_components import SECTION
from embank.service.http.hops_geometry import design_line, meshes
from embank.service.http.routes.designs import patch_design
from embank.service.http.routes.preview import previewed
from embank.service.pipeline import revision_checks
from embank.service.storage import queries, store

PART_KEYS = ("swale", "front_face", "crest", "back_face")


def embankment(ctx: Context, who, inputs: dict, unit_m: float) -> dict[str, Any]:
    line = design_line(ctx, inputs["site"], inputs, unit_m, component="Embankment", required=True)
    return _designed(ctx, who, inputs, unit_m, line)


def preview(ctx: Context, who, inputs: dict, unit_m: float) -> dict[str, Any]:
    line = design_line(ctx, inputs["site"], inputs, unit_m, component="Preview", required=False)
    values = _designed(ctx, who, inputs, unit_m, line)
    with ctx.db.read() as session:
        design = store.get_design(
            session, store.get_site(session, inputs["site"]), inputs["design"]
        )
        latest = _latest_volumes(session, inputs["site"], design)
    cut, fill = (json.loads(values[k]["data"]) for k in ("cut", "fill"))
    values["cut_change"] = None if latest is None else item("Number", cut - latest[0])
    values["fill_change"] = None if latest is None else item("Number", fill - latest[1])
    return values


def _latest_volumes(session, site: str, design) -> tuple[float, float] | None:
    """(cut, fill) [m3] of the design's latest revision, None before its first."""
    if queries.last_number(session, site, design.id) == 0:
        return None
    volumes = queries.latest_revision(session, design).volumes or {}
    return float(volumes.get("cut_m3") or 0.0), float(volumes.get("fill_m3") or 0.0)


def save_spec(ctx: Context, who, inputs: dict, unit_m: float) -> dict[str, Any]:
    line = design_line(ctx, inputs["site"], inputs, unit_m, component="Save", required=False)
    overrides = _overrides(inputs, line)
    if not overrides:
        raise HopsInputError(
            "Save as spec revision: connect a section parameter or a new line (nothing to save)"
        )
    patch = DesignPatch(overrides=overrides, confirm_locked_change=bool(inputs["confirm"]))
    saved = patch_design(inputs["site"], inputs["design"], patch, ctx=ctx, who=who)
    return {
        "design": item("Integer", saved.id),
        "latest_revision": item("Integer", saved.latest_revision),
        "state": item("Text", saved.state),
    }


def checks(ctx: Context, who, inputs: dict, unit_m: float) -> dict[str, Any]:
    """The checks kept with the revision (made by the workers after it)."""
    from embank.design.checks import headline_sentence

    site = inputs["site"]
    who.require("read", site)
    with ctx.db.read() as session:
        design = store.get_design(session, store.get_site(session, site), inputs["design"])
        number = inputs["revision"] or queries.last_number(session, site, design.id)
        revision = store.get_revision(session, design, number)
        head = (revision.volumes or {}).get("checks") or {"state": "pending"}
        report = revision.checks
    warnings = []
    if head.get("state") != "done":
        warnings = [
            f"the checks of revision {number} are {head['state']}: {head.get('error', 'not made yet')}"
        ]
    done = head.get("state") == "done"
    return {
        "warnings": warnings,
        "number": item("Integer", number),
        "state": item("Text", head["state"]),
        "checks": item("Text", headline_sentence(head)) if done else None,
        "drains": None if head.get("drains") is None else item("Boolean", head["drains"]),
        "ponds": item("Integer", head["ponds"]) if done else None,
        "messages": [item("Text", m) for m in (report or {}).get("messages", [])],
    }


def _overrides(inputs: dict, line: list[list[float]] | None) -> dict[str, Any]:
    overrides: dict[str, Any] = {} if line is None else {"design_line": line}
    return overrides | {SECTION[k]: inputs[k] for k in SECTION if inputs.get(k) is not None}


def _designed(ctx: Context, who, inputs: dict, unit_m: float, line) -> dict[str, Any]:
    """The design of the inputs computed and not stored: meshes, volumes, balance, checks."""
    from importlib.resources import files

    site = inputs["site"]
    who.require("read", site)
    design_id = inputs["design"] or None
    spec = None
    if design_id is None:
        spec = json.loads(files("embank.examples").joinpath("s-curve.json").read_text())
    else:
        with ctx.db.read() as session:
            design = store.get_design(session, store.get_site(session, site), design_id)
            spec = queries.design_facts(design).spec
    spec = _with_overrides(spec, _overrides(inputs, line))
    step = inputs["step"] or 1
    survey_id = inputs["survey"] or None
    with previewed(
        ctx, who, site, "hops", step, design_id=design_id, spec=spec, survey_id=survey_id
    ) as done:
        result = done.result
        found = meshes(ctx, who, result.desired, result.part, step, done.deadline, unit_m)
        headline = _checks_headline(ctx, spec, done)
    names = [n for n in PART_KEYS if n in found]
    return {
        "warnings": _balance_warnings(result),
        "mesh": found.get("desired"),
        **volume_items(result.volumes.cut_m3, result.volumes.fill_m3, result.free_value),
        "balanced": item("Boolean", bool(result.balanced)),
        "imbalance": item("Number", float(result.imbalance_m3)),
        "checks": None if headline is None else item("Text", headline),
        "parts": [found[n] for n in names],
        "part_names": [item("Text", n) for n in names],
    }


def _with_overrides(spec: dict, overrides: dict) -> dict:
    from embank.design.overrides import spec_with_overrides

    try:
        return spec_with_overrides(spec, overrides) if overrides else spec
    except DOMAIN_ERRORS as exc:
        raise DesignRejected(f"spec: {exc}") from None


def _checks_headline(ctx: Context, spec: dict, done) -> str | None:
    """The design checks' headline of a computed design (None when the engine makes none)."""
    from embank.design.checks import headline, headline_sentence

    result = done.result
    report, error = revision_checks.attempt(
        ctx.engine,
        spec,
        desired=result.desired,
        part=result.part,
        design_line_xy=result.design_line_xy,
        original=done.original,
        current=done.current,
        free_parameter=result.free_parameter,
        free_value=result.free_value,
    )
    if report is None:
        return None if error is None else f"the checks failed: {error}"
    return headline_sentence(headline(report, None))


def _balance_warnings(result) -> list[str]:
    """The warning Hops shows (orange) when the free parameter found no balance."""
    if result.balanced:
        return []
    return [
        f"the design does not balance: {abs(result.imbalance_m3):,.1f} m3 of soil "
        f"{'missing' if result.imbalance_m3 > 0 else 'left over'} at {result.free_parameter} "
        f"= {result.free_value:g} (cut {result.volumes.cut_m3:,.1f} m3, fill "
        f"{result.volumes.fill_m3:,.1f} m3)"
    ]


def volume_items(cut_m3: float, fill_m3: float, free_value: float) -> dict:
    return {
        "cut": item("Number", float(cut_m3)),
        "fill": item("Number", float(fill_m3)),
        "free_value": item("Number", float(free_value)),
    }
