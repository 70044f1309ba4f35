"""The site's fused state: newest known height per cell with its provenance; overlap figures."""

import numpy as np
import pytest

from embank.service.pipeline.site_state import (
    NEVER_KNOWN,
    first_state,
    fuse_survey,
    overlap_of,
    taken_of_cells,
)
from embank.terrain.elevation_map import ElevationMap
from embank.terrain.frame import MapFrame

FRAME = MapFrame(0.0, 0.0, 1.0, 2, 3)
NAN = np.nan


def _map(rows) -> ElevationMap:
    return ElevationMap(FRAME, np.array(rows, dtype=np.float32))


def test_a_first_survey_is_the_state_and_its_unknown_cells_are_never_known():
    state = first_state(_map([[1, 2, NAN], [4, 5, 6]]), 7, 100.0)
    assert np.array_equal(state.survey_id, [[7, 7, NEVER_KNOWN], [7, 7, 7]])
    assert np.array_equal(state.taken_s, [[100, 100, -np.inf], [100, 100, 100]])


def test_a_window_sets_the_cells_it_knows_and_the_rest_keep_their_height_and_provenance():
    state = first_state(_map([[1, 2, NAN], [4, 5, 6]]), 7, 100.0)
    window = _map([[NAN, 9, 8], [NAN, NAN, NAN]])
    fused = fuse_survey(state, window, 8, 200.0)
    assert np.array_equal(fused.elevation.z_m, np.array([[1, 9, 8], [4, 5, 6]], np.float32))
    assert np.array_equal(fused.survey_id, [[7, 8, 8], [7, 7, 7]])
    assert np.array_equal(fused.taken_s, [[100, 200, 200], [100, 100, 100]])
    assert np.array_equal(state.elevation.z_m[0], np.array([1, 2, NAN], np.float32), equal_nan=True)


def test_an_older_survey_uploaded_late_does_not_overwrite_newer_heights():
    base = first_state(_map([[1, 1, 1], [1, 1, 1]]), 1, 100.0)
    newer = fuse_survey(base, _map([[2, NAN, NAN], [NAN, NAN, NAN]]), 2, 300.0)
    late = fuse_survey(newer, _map([[5, 5, NAN], [NAN, NAN, NAN]]), 3, 200.0)
    assert np.array_equal(late.elevation.z_m, np.array([[2, 5, 1], [1, 1, 1]], np.float32))
    assert np.array_equal(late.survey_id, [[2, 3, 1], [1, 1, 1]])


def test_a_survey_on_another_grid_is_refused():
    state = first_state(_map([[1, 2, 3], [4, 5, 6]]), 1, 0.0)
    other = ElevationMap(MapFrame(0.0, 0.0, 0.5, 2, 3), np.zeros((2, 3), np.float32))
    with pytest.raises(ValueError, match="state's grid"):
        fuse_survey(state, other, 2, 1.0)


def test_overlap_counts_the_survey_cells_the_state_knows_and_their_median_offset():
    state = np.array([[0, 0, NAN], [0, 0, 0]], dtype=np.float32)
    survey = np.array([[447, 446, 1], [NAN, 448, NAN]], dtype=np.float32)
    overlap = overlap_of(state, survey)
    assert (overlap.survey_cells, overlap.overlap_cells) == (4, 3)
    assert overlap.overlap_share == 0.75
    assert overlap.median_abs_dz_m == 447.0


def test_a_survey_with_no_common_cell_has_no_median():
    overlap = overlap_of(np.full((1, 2), NAN, np.float32), np.ones((1, 2), np.float32))
    assert (overlap.overlap_cells, overlap.overlap_share, overlap.median_abs_dz_m) == (0, 0.0, None)


def test_taken_of_cells_looks_up_each_cells_survey():
    ids = np.array([[0, 3], [5, 3]], dtype=np.int32)
    taken = taken_of_cells(ids, {3: 30.0, 5: 50.0})
    assert np.array_equal(taken, [[-np.inf, 30.0], [50.0, 30.0]])
    with pytest.raises(ValueError, match="lacks a survey id"):
        taken_of_cells(ids, {3: 30.0})
