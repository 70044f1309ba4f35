"""Progress: share of volume moved (over the footprint, above the noise floor) and normal error."""

from __future__ import annotations

import math

import numpy as np
import pytest

from design.parts import Part
from service.progress import MOVED_NOISE_FLOOR_M, progress_of
from terrain.elevation_map import ElevationMap
from terrain.frame import MapFrame

FRAME = MapFrame(0.0, 0.0, 1.0, 2, 2)
EVERYWHERE = np.full((2, 2), Part.CREST, np.uint8)


def m(values, frame: MapFrame = FRAME) -> ElevationMap:
    return ElevationMap(frame, np.array(values, dtype=np.float32))


def site_with_footprint():
    """A 4 x 4 site on flat ground at 0 m, the design on its middle 2 x 2 cells: cut and fill."""
    frame = MapFrame(0.0, 0.0, 1.0, 4, 4)
    part = np.zeros((4, 4), np.uint8)
    part[1:3, 1:3] = [[Part.SWALE, Part.FRONT_FACE], [Part.CREST, Part.BACK_FACE]]
    original = np.zeros((4, 4))
    desired = original.copy()
    desired[1:3, 1:3] = [[-0.5, -2.0], [1.0, 0.25]]  # needs 0.5 + 2 + 1 + 0.25 = 3.75 m x 1 m2
    return frame, part, original, desired


def test_half_way_on_the_footprint_with_noise_and_a_spoil_heap_outside_is_half_moved():
    frame, part, original, desired = site_with_footprint()
    rng = np.random.default_rng(5)
    current = rng.uniform(-0.04, 0.04, (4, 4))  # survey noise on every cell, below 5 cm
    current[0, 0] = 1.5  # a spoil heap outside the footprint: not the design's volume
    current[3, 3] = -0.8  # a hole outside the footprint
    current[1:3, 1:3] = (original + desired)[1:3, 1:3] / 2  # exactly half-way
    p = progress_of(m(original, frame), m(current, frame), m(desired, frame), part)
    assert p.moved_share == 0.5


def test_noise_below_the_floor_on_the_footprint_is_no_progress():
    frame, part, original, desired = site_with_footprint()
    noisy = np.full((4, 4), MOVED_NOISE_FLOOR_M * 0.9)  # toward the fill cells, off the cut ones
    p = progress_of(m(original, frame), m(noisy, frame), m(desired, frame), part)
    assert p.moved_share == 0.0


def test_overshoot_counts_its_need_and_the_wrong_way_counts_nothing():
    frame, part, original, desired = site_with_footprint()
    current = original.copy()
    current[1, 2] = -3.0  # dug 1 m deeper than the -2 m cut: 2 m of its need moved
    current[2, 2] = -0.5  # a 0.25 m fill cell dug instead: 0 moved
    p = progress_of(m(original, frame), m(current, frame), m(desired, frame), part)
    assert p.moved_share == 2.0 / 3.75


def test_footprint_cells_the_design_changes_less_than_the_floor_do_not_count():
    frame, part, original, desired = site_with_footprint()
    desired[1, 1] = -0.03  # 3 cm: nothing measurable to move on this cell
    current = desired.copy()
    current[1, 1] = 0.0
    current[1, 2] = -1.0  # half of the 2 m cut
    # needs 2 + 1 + 0.25 = 3.25 m, moved 1 + 1 + 0.25 = 2.25 m
    p = progress_of(m(original, frame), m(current, frame), m(desired, frame), part)
    assert p.moved_share == 2.25 / 3.25


def test_half_way_is_half_moved_with_flat_desired_surface():
    original, desired = m([[0, 0], [0, 0]]), m([[1, 1], [1, 1]])
    p = progress_of(original, m([[0.5, 0.5], [0.5, 0.5]]), desired, EVERYWHERE)
    assert p.moved_share == 0.5
    assert math.isclose(p.mean_error_m, 0.5)
    assert p.error_cells == 4


def test_done_when_current_equals_desired_and_nothing_to_move_is_done():
    flat = m([[2, 2], [2, 2]])
    assert progress_of(flat, flat, flat, EVERYWHERE).moved_share == 1.0
    assert progress_of(m([[0, 0], [0, 0]]), flat, flat, EVERYWHERE).moved_share == 1.0


def test_unknown_cells_drop_out_and_no_known_footprint_is_unknown():
    original, desired = m([[0, 0], [0, np.nan]]), m([[1, 1], [1, 1]])
    p = progress_of(original, m([[1, 0], [0, 5]]), desired, EVERYWHERE)
    assert p.moved_share == 1.0 / 3.0
    assert p.error_cells == 4
    outside = np.zeros((2, 2), np.uint8)
    assert progress_of(original, desired, desired, outside).moved_share is None


def test_a_part_array_of_another_shape_is_refused():
    flat = m([[0, 0], [0, 0]])
    with pytest.raises(ValueError, match="part must have the grid's shape"):
        progress_of(flat, flat, flat, np.zeros((3, 2), np.uint8))


def test_error_is_measured_along_the_normal_of_a_sloped_desired_surface():
    # desired z = x on a 1 m grid: slope 45 deg, so a 1 m vertical error is 1/sqrt(2) normal.
    desired = ElevationMap(FRAME, np.array([[0.5, 1.5], [0.5, 1.5]], np.float32))
    current = desired.with_z(desired.z_m + 1.0)
    assert math.isclose(
        progress_of(desired, current, desired, EVERYWHERE).mean_error_m,
        1 / math.sqrt(2),
        rel_tol=1e-6,
    )
