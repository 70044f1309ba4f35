import numpy as np
import pytest

from embank.fabrication.driving_path import DrivingPath
from embank.fabrication.machine import MachineSpec, Pose2
from embank.fabrication.policies import (
    LookaheadPolicy,
    PaperPolicy,
    PlanContext,
    predicted_stroke_m3,
)
from embank.fabrication.soil import SoilParams, Stroke, dig
from embank.terrain.elevation_map import ElevationMap
from embank.terrain.frame import MapFrame

FRAME = MapFrame(0.0, 0.0, 0.1, 100, 120)  # 12 m x 10 m
SPEC = MachineSpec()


def _context(z):
    """Machine on a straight path along y = 1 m; everything above y = 3 m is worked."""
    x_m, y_m = FRAME.cell_centers()
    mask = y_m > 3.0
    desired = np.zeros(FRAME.shape)
    path = DrivingPath(np.array([[0.0, 1.0], [12.0, 1.0]]))
    return PlanContext(
        ElevationMap(FRAME, z),
        ElevationMap(FRAME, desired),
        mask,
        mask,
        np.where(mask, x_m, np.nan),
        path,
        Pose2(6.0, 1.0, 0.0),
        6.0,
        SPEC,
        (0.5, 0.5),
        np.where(mask, desired, np.nan),
    )


def _two_piles():
    z = np.zeros(FRAME.shape)
    z[60, 40] = 1.0  # a tall single cell (0.01 m3) at (4.05, 6.05)
    z[50:70, 70:90] = 0.3  # a wide low pile (1.2 m3) at x 7..9, y 5..7
    return z


def test_paper_takes_the_biggest_blob_and_lookahead_the_best_stroke():
    ctx = _context(_two_piles())
    paper = PaperPolicy(alpha_deg=0.0).excavation_target(ctx)
    assert 70 <= paper.col < 90  # the biggest blob, not the tall cell
    look = LookaheadPolicy().excavation_target(ctx)
    assert 70 <= look.col < 90 and look.mode == "dig"


def test_predicted_stroke_is_the_simulated_dig_on_the_map():
    ctx = _context(_two_piles())
    point = LookaheadPolicy().excavation_target(ctx)
    predicted = predicted_stroke_m3(ctx, ctx.pose, point)
    r = ctx.pose.distance_to(point.x_m, point.y_m)
    stroke = Stroke(
        (point.x_m, point.y_m),
        (6.0, 1.0),
        SPEC.bucket_width_m,
        min(SPEC.stroke_length_m, r - SPEC.reach_min_m),
        SPEC.max_cut_depth_m,
        SPEC.bucket_volume_m3,
        0.0,
    )
    z = _two_piles()
    res = dig(
        z, z, ctx.stroke_desired_m, FRAME, stroke, SoilParams(swell_factor=1.0, loss_fraction=0.0)
    )
    assert predicted == pytest.approx(res.cut_bank_m3, rel=1e-6) and 0.1 < predicted <= 0.5 + 1e-9


def test_nothing_left_means_no_target():
    ctx = _context(np.full(FRAME.shape, 0.005))
    assert PaperPolicy().excavation_target(ctx) is None
    assert LookaheadPolicy().excavation_target(ctx) is None


def test_digging_reach_is_a_cone_around_the_paths_normal_dumping_is_the_ring():
    """Fig. 10: the arm works orthogonally to the line; within max_approach_deg only."""
    ctx = _context(np.zeros(FRAME.shape))  # pose (6, 1), path along x: the normal is y
    r, c = FRAME.index_of(np.array([6.05, 6.05 + 5.0 * np.tan(np.radians(20.0))]), 6.05)
    dig_reach, dump_reach = ctx.reach_now(), ctx.reach_now(dump=True)
    # (6.05, 6.05): straight ahead along the normal; 20 deg off: outside the 15 deg cone
    assert dig_reach[int(r[0]), int(c[0])] and dump_reach[int(r[0]), int(c[0])]
    assert not dig_reach[int(r[1]), int(c[1])] and dump_reach[int(r[1]), int(c[1])]
    x_m, y_m = FRAME.cell_centers()
    off_deg = np.degrees(np.arctan2(np.abs(x_m - 6.0), np.abs(y_m - 1.0)))
    assert (off_deg[dig_reach] <= SPEC.max_approach_deg + 1e-9).all()
    ring = dump_reach & (np.hypot(x_m - 6.0, y_m - 1.0) <= SPEC.reach_max_m)
    assert (dig_reach == (ring & (off_deg <= SPEC.max_approach_deg))).all()


def test_policy_docstrings_name_the_thresholds_the_policies_use():
    import re

    from embank.fabrication import policies

    look = policies.LookaheadPolicy()
    first_line = policies.LookaheadPolicy.__doc__.splitlines()[0]
    assert float(re.search(r"theta- = (-?[\d.]+) m", first_line).group(1)) == look.theta_minus_m
    module = policies.__doc__
    found = re.search(r"theta\+ = ([\d.]+) m,\s+theta- = (-?[\d.]+) m", module)
    assert (float(found.group(1)), float(found.group(2))) == (
        look.theta_plus_m,
        look.theta_minus_m,
    )
