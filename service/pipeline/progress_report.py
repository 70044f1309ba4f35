"""The figures of a revision's progress report (GET .../revisions/{n}/report): one value,
computed once, that the PDF and the HTML both print (service.http.report_out).

On the maps of the revision (service.storage.queries.revision_maps: original = the fused
state after the design's first survey, current = after the survey that caused the revision,
desired, part):

    designed       desired against original on the footprint (part != OUTSIDE): the soil
                   the design moves, as the revision's volumes (cut_m3, fill_m3) count it
    moved          current against original on every cell known in both: the soil moved so
                   far, as the revision's cut_so_far_m3 and fill_so_far_m3 count it
    still to move  desired against current on the footprint

cut = volume where the second lies below the first, fill where above (terrain.volumes, bank
and placed volumes as surveyed: the swell factor does not enter). The error is the paper's,
per part (service.pipeline.progress).

Machine hours are not recorded by any machine; they are estimated from the times of its
stored poses: the time between two consecutive poses counts as work when they are at most
MAX_POSE_GAP_S apart (a machine at work reports its pose every second or so; a longer
silence is a pause, a break or the machine switched off).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from datetime import datetime
from types import MappingProxyType
from typing import Any

import numpy as np

from embank.service.pipeline.progress import (
    MOVED_NOISE_FLOOR_M,
    build_error_of,
    error_map_m,
    moved_share_of,
)
from embank.terrain.elevation_map import ElevationMap
from embank.terrain.parts import Part
from embank.terrain.volumes import cut_fill_m3

MAX_POSE_GAP_S = 300.0


@dataclass(frozen=True)
class StateVolumes:
    """The soil between two states [m3], over the cells counted."""

    cut_m3: float
    fill_m3: float
    cells: int  # counted: known in both (and on the footprint where it applies)

    @property
    def net_m3(self) -> float:
        return self.fill_m3 - self.cut_m3


@dataclass(frozen=True)
class MachineHours:
    """A machine's estimated working time from its poses (module docstring)."""

    machine: str
    hours: float
    poses: int
    first_at: datetime | None
    last_at: datetime | None


@dataclass(frozen=True)
class ReportFacts:
    """What the report says of the site, the design and the revision (from storage)."""

    site: str
    crs: str | None
    design_id: int
    design_name: str
    number: int
    cause: str
    made_at: datetime
    survey_id: int | None
    survey_taken_at: datetime | None
    original_survey_id: int | None
    original_taken_at: datetime | None
    checks: Mapping[str, Any] | None  # the stored headline (schemas.service.RevisionChecksPublic)
    machine_hours: tuple[MachineHours, ...]  # of each machine of the design, by name


@dataclass(frozen=True, eq=False)  # it holds arrays: == compares identity
class ProgressReport:
    """Every figure of the report, and the maps it draws (all on the site's grid)."""

    facts: ReportFacts
    designed: StateVolumes
    moved: StateVolumes
    left: StateVolumes
    moved_share: float | None
    mean_error_m: float | None
    p95_abs_error_m: float | None
    error_by_part_m: Mapping[str, float]
    current: ElevationMap
    desired: ElevationMap
    error: ElevationMap  # signed normal error of current against desired [m]
    part: np.ndarray = field(repr=False)


def progress_report(facts: ReportFacts, maps: Mapping[str, Any]) -> ProgressReport:
    """The report of a revision from its facts and maps (original, current, desired, part)."""
    original, current, desired = maps["original"], maps["current"], maps["desired"]
    part = np.asarray(maps["part"])
    footprint = part != Part.OUTSIDE
    error = build_error_of(current, desired, part)
    moved_share = moved_share_of(
        original.z_m, current.z_m, desired.z_m, footprint, noise_floor_m=MOVED_NOISE_FLOOR_M
    )
    return ProgressReport(
        facts=facts,
        designed=state_volumes(original, desired, mask=footprint),
        moved=state_volumes(original, current),
        left=state_volumes(current, desired, mask=footprint),
        moved_share=moved_share,
        mean_error_m=error.mean_error_m,
        p95_abs_error_m=error.p95_abs_error_m,
        error_by_part_m=MappingProxyType(dict(error.mean_error_by_part_m)),
        current=current,
        desired=desired,
        error=desired.with_z(error_map_m(current, desired)),
        part=part,
    )


def state_volumes(
    first: ElevationMap, second: ElevationMap, *, mask: np.ndarray | None = None
) -> StateVolumes:
    """Cut and fill of second against first (terrain.volumes), over the cells known in both
    (and in mask)."""
    cut, fill = cut_fill_m3(first, second, mask=mask)
    known = np.isfinite(first.z_m) & np.isfinite(second.z_m)
    if mask is not None:
        known &= mask
    return StateVolumes(cut + 0.0, fill, int(np.count_nonzero(known)))  # -0.0 reads 0


def machine_hours(
    machine: str, stamps: Iterable[datetime], *, max_gap_s: float = MAX_POSE_GAP_S
) -> MachineHours:
    """A machine's working time from its pose times in time order, read once (a stream of
    stored poses): the sum of the gaps between consecutive poses of at most max_gap_s (a
    gap backwards in time counts nothing)."""
    if not max_gap_s > 0:
        raise ValueError(f"max_gap_s must be > 0, got {max_gap_s}")
    seconds, count = 0.0, 0
    first: datetime | None = None
    last: datetime | None = None
    for moment in stamps:
        if last is not None and 0.0 <= (gap := (moment - last).total_seconds()) <= max_gap_s:
            seconds += gap
        first = moment if first is None else first
        last, count = moment, count + 1
    return MachineHours(machine, seconds / 3600.0, count, first, last)
