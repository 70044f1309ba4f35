"""The design checks of a revision (design/checks.py), made once with it and kept in its row.

The report is made from the revision in its stored form (float32 heights, the part layer,
the design line as the row keeps it), so the report made when the revision is stored and
one made later from its row (rows from before migration 0006, made once and then kept) are
the same, bit for bit. The revision's summary carries the headline of the report: its
counts, whether the swale carries the design storm, and whether the swale stopped
draining after the revision before (``stops_draining``, design.checks.headline).

The checks are advisory: a failure in them is written into the headline and never costs
the revision.
"""

from __future__ import annotations

import json
from typing import TYPE_CHECKING, Any

import numpy as np
from sqlalchemy import select, update
from sqlalchemy.orm import Session

from embank.service.pipeline.engine import CheckReport, DesignEngine
from embank.service.storage import models
from embank.terrain.elevation_map import ElevationMap

if TYPE_CHECKING:
    from embank.design.result import RevisionResult
    from embank.design.spec_fields import SpecDocument


def stored_line(design_line_xy: np.ndarray) -> list[list[float]]:
    """The design line as a revision row keeps it: [x, y] vertices rounded to 0.1 mm."""
    return np.asarray(design_line_xy, dtype=float).reshape(-1, 2).round(4).tolist()


def report_of(
    engine: DesignEngine, spec_doc: SpecDocument, **revision: object
) -> CheckReport | None:
    """The engine's check report of a stored revision (desired, part, design_line_xy,
    original, current, free_parameter, free_value); None when the engine makes none."""
    make = getattr(engine, "check_report", None)
    return None if make is None else make(spec_doc, **revision)


def report_of_result(
    engine: DesignEngine,
    spec_doc: SpecDocument,
    result: RevisionResult,
    desired: ElevationMap,
    part: np.ndarray,
    original: ElevationMap,
    current: ElevationMap,
) -> tuple[CheckReport | None, str | None]:
    """(report, None), or (None, the error) when the checks fail: the report of a computed
    revision as it will be stored (desired on the site's grid, part as uint8)."""
    try:
        report = report_of(
            engine,
            spec_doc,
            desired=ElevationMap(desired.frame, np.asarray(desired.z_m, dtype="<f4")),
            part=part,
            design_line_xy=np.asarray(stored_line(result.design_line_xy)).reshape(-1, 2),
            original=original,
            current=current,
            free_parameter=str(result.free_parameter),
            free_value=float(result.free_value),
        )
        return report, None
    except Exception as exc:  # noqa: BLE001  (advisory: see the module docstring)
        return None, f"{type(exc).__name__}: {exc}"


def storable(report: CheckReport | None) -> CheckReport | None:
    """The report if a JSON column takes it as it is (PostgreSQL's JSON refuses NaN), else None."""
    if report is None:
        return None
    try:
        json.dumps(report, allow_nan=False)
    except ValueError:
        return None
    return report


def previous_drains(session: Session, design_id: int, number: int) -> bool | None:
    """Whether the swale of revision number - 1 drains (None for the first, or unknown)."""
    if number <= 1:
        return None
    volumes = session.execute(
        select(models.Revision.volumes).where(
            models.Revision.design_id == design_id, models.Revision.number == number - 1
        )
    ).scalar_one_or_none()
    return ((volumes or {}).get("checks") or {}).get("drains")


def headline(
    report: CheckReport | None, error: str | None, previous: bool | None
) -> dict[str, Any] | None:
    """What the revision summary carries of its checks (schemas.service.RevisionChecksPublic):
    design.checks.headline, or the error when the checks failed."""
    from embank.design.checks import headline as design_headline

    if report is None:
        return None if error is None else {"error": error}
    return design_headline(report, previous)


def keep_report(session: Session, revision_id: int, report: CheckReport) -> None:
    """Store the report of a revision stored without one (the first writer wins)."""
    if storable(report) is None:
        return
    session.execute(
        update(models.Revision)
        .where(models.Revision.id == revision_id, models.Revision.checks.is_(None))
        .values(checks=report)
    )
