"""Progress: share of volume moved (over the footprint, above the noise floor) and normal error
(over the worked parts, per part and its 95th percentile)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from embank.service.pipeline.progress import MOVED_NOISE_FLOOR_M, build_error_of, progress_of
from embank.terrain.elevation_map import ElevationMap
from embank.terrain.frame import MapFrame
from embank.terrain.metrics import mean_abs_error_m, p95_abs_error_m
from embank.terrain.parts import Part

FRAME = MapFrame(0.0, 0.0, 1.0, 2, 2)
EVERYWHERE = np.full((2, 2), Part.FRONT_FACE, np.uint8)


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


def parted_site():
    """A 6 x 6 flat site at 0 m; design cells: swale (0..1, 1..4), front face (2, 1..4) and
    crest (3, 1..4). The rest of the site is off the design."""
    frame = MapFrame(0.0, 0.0, 1.0, 6, 6)
    part = np.zeros((6, 6), np.uint8)
    part[0:2, 1:5] = Part.SWALE
    part[2, 1:5] = Part.FRONT_FACE
    part[3, 1:5] = Part.CREST
    return frame, part


def test_error_is_over_the_worked_parts_not_diluted_by_cells_off_the_design():
    # Survey = desired + 0.1 m on the worked cells, + 0.3 m on the crest, + 1 m off the design.
    frame, part = parted_site()
    desired = np.zeros((6, 6))
    current = np.where(part == Part.OUTSIDE, 1.0, 0.1)
    current[part == Part.CREST] = 0.3
    p = progress_of(m(desired, frame), m(current, frame), m(desired, frame), part)
    tenth = float(np.float32(0.1))  # heights are float32
    assert p.mean_error_m == tenth
    assert p.p95_abs_error_m == tenth
    assert p.error_cells == 12
    assert p.mean_error_by_part_m == {
        "swale": tenth,
        "front_face": tenth,
        "crest": float(np.float32(0.3)),
    }


def test_error_on_a_sloped_face_is_the_vertical_error_times_the_cosine_of_the_slope():
    # desired z = tan(35 deg) x: a 3 cm vertical error is 2.46 cm along the normal (FACTS.md).
    frame, part = parted_site()
    x, _ = frame.cell_centers()
    desired = m(np.tan(np.radians(35.0)) * x, frame)
    current = desired.with_z(np.where(part == Part.OUTSIDE, desired.z_m + 1.0, desired.z_m + 0.03))
    error = build_error_of(current, desired, part)
    assert math.isclose(error.mean_error_m, 0.03 * math.cos(math.radians(35.0)), rel_tol=1e-4)
    assert round(100 * error.mean_error_m, 2) == 2.46
    assert math.isclose(error.p95_abs_error_m, error.mean_error_m, rel_tol=1e-4)
    assert error.error_cells == 12


def test_a_footprint_without_worked_parts_has_no_mean_but_its_parts_have_one():
    frame, part = parted_site()
    part[part != Part.CREST] = Part.OUTSIDE
    flat = m(np.zeros((6, 6)), frame)
    error = build_error_of(flat.with_z(flat.z_m + 0.25), flat, part)
    assert error.mean_error_m is None and error.p95_abs_error_m is None
    assert error.error_cells == 0
    assert error.mean_error_by_part_m == {"crest": 0.25}
    nothing = build_error_of(flat, flat, np.zeros((6, 6), np.uint8))
    assert (nothing.mean_error_m, nothing.error_cells, nothing.mean_error_by_part_m) == (
        None,
        0,
        {},
    )


def test_the_footprint_window_gives_the_metrics_of_the_whole_grid():
    # A small design (with unknown cells) on a rough 40 x 50 site: cropping to the footprint
    # must not change terrain.metrics' numbers, also where the design touches the grid's edge.
    rng = np.random.default_rng(11)
    frame = MapFrame(0.0, 0.0, 0.5, 40, 50)
    desired = m(rng.normal(0.0, 1.0, (40, 50)), frame)
    noisy = desired.z_m + rng.normal(0.0, 0.2, (40, 50)).astype(np.float32)
    noisy[12, 20] = np.nan
    current = desired.with_z(noisy)
    for rows, cols in ((slice(10, 17), slice(18, 30)), (slice(0, 5), slice(44, 50))):
        part = np.zeros((40, 50), np.uint8)
        part[rows, cols] = rng.choice([1, 2, 3, 4], size=part[rows, cols].shape)
        worked = (part == Part.SWALE) | (part == Part.FRONT_FACE)
        error = build_error_of(current, desired, part)
        assert error.mean_error_m == mean_abs_error_m(current, desired, mask=worked)
        assert error.p95_abs_error_m == p95_abs_error_m(current, desired, mask=worked)
        for label in (Part.SWALE, Part.FRONT_FACE, Part.CREST, Part.BACK_FACE):
            assert error.mean_error_by_part_m[label.key] == mean_abs_error_m(
                current, desired, mask=part == label
            )


def test_a_mesh_plan_is_measured_over_its_whole_footprint():
    from embank.design.revision import compute_revision

    frame = MapFrame(0.0, 0.0, 0.5, 20, 20)
    ground = m(np.full((20, 20), 100.0), frame)
    square = {
        "name": "pad",
        "vertices": [[2, 2, 100.5], [8, 2, 100.5], [8, 8, 100.5], [2, 8, 100.5]],
        "faces": [[0, 1, 2], [0, 2, 3]],
    }
    result = compute_revision({"kind": "mesh_plans", "plans": [square]}, ground, ground)
    footprint = np.asarray(result.part) != Part.OUTSIDE
    assert footprint.any() and not footprint.all()
    current = result.desired.with_z(np.where(footprint, result.desired.z_m + 0.125, 7.0))
    error = build_error_of(current, result.desired, result.part)
    # All footprint cells count (the 0.5 m step at the pad's rim tilts the normal there).
    everywhere = mean_abs_error_m(current, result.desired, mask=footprint)
    assert error.mean_error_m == everywhere and 0.12 < everywhere <= 0.125
    assert error.p95_abs_error_m == 0.125
    assert error.error_cells == int(footprint.sum())
    assert error.mean_error_by_part_m == {"front_face": everywhere}
