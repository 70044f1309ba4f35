"""Progress: share of volume moved and normal error, on tiny analytic maps."""

from __future__ import annotations

import math

import numpy as np

from service.progress import progress_of
from terrain.elevation_map import ElevationMap
from terrain.frame import MapFrame

FRAME = MapFrame(0.0, 0.0, 1.0, 2, 2)


def m(values) -> ElevationMap:
    return ElevationMap(FRAME, np.array(values, dtype=np.float32))


def test_half_way_is_half_moved_with_flat_desired_surface():
    original, desired = m([[0, 0], [0, 0]]), m([[1, 1], [1, 1]])
    p = progress_of(original, m([[0.5, 0.5], [0.5, 0.5]]), desired)
    assert p.moved_share == 0.5
    assert math.isclose(p.mean_error_m, 0.5)
    assert p.error_cells == 4


def test_done_when_current_equals_desired_and_nothing_to_move_is_done():
    flat = m([[2, 2], [2, 2]])
    assert progress_of(flat, flat, flat).moved_share == 1.0
    assert progress_of(m([[0, 0], [0, 0]]), flat, flat).moved_share == 1.0


def test_overshoot_is_clipped_and_unknown_cells_drop_out():
    original, desired = m([[0, 0], [0, np.nan]]), m([[1, 1], [1, 1]])
    p = progress_of(original, m([[3, 3], [3, 3]]), desired)
    assert p.moved_share == 0.0  # 2 m too high everywhere: further from done than at the start
    assert p.error_cells == 4


def test_error_is_measured_along_the_normal_of_a_sloped_desired_surface():
    # desired z = x on a 1 m grid: slope 45 deg, so a 1 m vertical error is 1/sqrt(2) normal.
    desired = ElevationMap(FRAME, np.array([[0.5, 1.5], [0.5, 1.5]], np.float32))
    current = desired.with_z(desired.z_m + 1.0)
    assert math.isclose(
        progress_of(desired, current, desired).mean_error_m, 1 / math.sqrt(2), rel_tol=1e-6
    )
