"""The progress report's figures on tiny hand-built maps: the volumes designed, moved and
still to move, the machine hours from pose times, and the rows both formats print."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

import numpy as np
import pytest

from embank.design.plan_maps import scale_bar_m
from embank.service.http.report_out import report_rows
from embank.service.pipeline.progress_report import (
    MachineHours,
    ReportFacts,
    machine_hours,
    progress_report,
    state_volumes,
)
from embank.terrain.elevation_map import ElevationMap
from embank.terrain.frame import MapFrame
from embank.terrain.parts import Part

FRAME = MapFrame(0.0, 0.0, 0.5, 4, 6)  # cells of 0.25 m2
T0 = datetime(2026, 12, 24, 8, 0, tzinfo=UTC)


def _map(z: np.ndarray) -> ElevationMap:
    return ElevationMap(FRAME, np.asarray(z, dtype=np.float32))


def _facts(*hours: MachineHours) -> ReportFacts:
    return ReportFacts(
        site="s",
        crs=None,
        design_id=3,
        design_name="d",
        number=2,
        cause="survey",
        made_at=T0,
        survey_id=7,
        survey_taken_at=T0,
        original_survey_id=5,
        original_taken_at=T0 - timedelta(days=1),
        checks={"state": "done", "drains": True, "ponds": 2},
        machine_hours=hours,
    )


def _seconds(at, **how) -> float:
    return 3600 * machine_hours("m", at, **how).hours


def test_working_time_sums_the_gaps_of_at_most_the_limit():
    at = [T0 + timedelta(seconds=s) for s in (0, 1, 3, 1000, 1001.5)]
    assert _seconds(at) == pytest.approx(1 + 2 + 1.5)  # the 997 s silence is a pause
    assert _seconds(at, max_gap_s=1000) == pytest.approx(1001.5)
    hours = machine_hours("heap1", iter(at))  # read once, as a stream of rows
    assert (hours.machine, hours.poses, hours.first_at, hours.last_at) == (
        "heap1",
        5,
        at[0],
        at[-1],
    )
    assert _seconds(list(reversed(at))) == 0.0  # backwards in time: nothing
    assert machine_hours("m", []) == MachineHours("m", 0.0, 0, None, None)
    with pytest.raises(ValueError, match="max_gap_s"):
        machine_hours("m", at, max_gap_s=0)


def test_state_volumes_of_a_prism_count_its_cells_and_the_mask():
    flat = np.zeros((4, 6))
    raised = flat.copy()
    raised[1:3, 2:4] = 0.5  # 4 cells of 0.25 m2 by 0.5 m: 0.5 m3
    raised[0, 0] = np.nan
    v = state_volumes(_map(flat), _map(raised))
    assert (v.cut_m3, v.fill_m3, v.net_m3, v.cells) == (0.0, 0.5, 0.5, 23)
    mask = np.zeros((4, 6), dtype=bool)
    mask[1, 2] = True
    assert state_volumes(_map(raised), _map(flat), mask=mask).cut_m3 == 0.125


def test_designed_moved_and_left_of_a_half_built_pad():
    original = np.zeros((4, 6))
    desired = original.copy()
    desired[1:3, 1:5] = 1.0  # 8 footprint cells to fill 1 m: 2 m3
    current = original.copy()
    current[1:3, 1:5] = 0.5  # half of it placed
    current[3, 5] = 0.2  # a heap off the footprint: moved, not designed
    part = np.where(desired > 0, Part.FRONT_FACE, Part.OUTSIDE).astype(np.uint8)
    maps = {"original": _map(original), "current": _map(current), "desired": _map(desired)}
    stamps = (T0, T0 + timedelta(seconds=30), T0 + timedelta(seconds=60))
    hours = (machine_hours("heap1", stamps), machine_hours("heap2", ()))
    report = progress_report(_facts(*hours), {**maps, "part": part})
    assert (report.designed.fill_m3, report.designed.cells) == (2.0, 8)
    assert report.moved.fill_m3 == pytest.approx(1.0 + 0.05) and report.moved.cells == 24
    assert (report.left.fill_m3, report.left.cut_m3, report.left.cells) == (1.0, 0.0, 8)
    assert report.moved_share == pytest.approx(0.5)
    assert [(m.machine, m.hours, m.poses) for m in hours] == [
        ("heap1", 60 / 3600, 3),
        ("heap2", 0.0, 0),
    ]
    rows = dict(report_rows(report))
    volumes = dict(rows["Volumes [m3]"])
    assert volumes["designed (desired vs first survey, footprint)"] == (
        "cut 0.00, fill 2.00, net 2.00 (8 cells)"
    )
    assert volumes["still to move (desired vs current, footprint)"] == (
        "cut 0.00, fill 1.00, net 1.00 (8 cells)"
    )
    hours = dict(rows["Machine hours (estimated)"])
    assert hours["machine heap1"].startswith("0.02 h (60 s) from 3 poses, 2026-12-24 08:00:00 UTC")
    assert dict(rows["Design checks"]) == {
        "state": "done",
        "swale drains": "yes",
        "ponds on the design": "2",
    }
    assert dict(rows["Site and revision"])["CRS"] == "none (local metres)"


@pytest.mark.parametrize(("span_m", "bar_m"), [(20.0, 2.0), (100.0, 20.0), (7.0, 1.0), (0.3, 0.05)])
def test_the_scale_bar_is_a_round_length_of_at_most_a_fifth_of_the_span(span_m, bar_m):
    assert scale_bar_m(span_m) == pytest.approx(bar_m)
