"""terrain.plausibility: height bounds, spikes and reference coverage on tiny grids."""

from __future__ import annotations

import numpy as np
import pytest

from embank.terrain import plausibility as p

NAN = np.nan


def ramp() -> np.ndarray:
    """4 x 5 cells, z = col + 0.5 (a slope of one metre per cell along x)."""
    return np.tile(np.arange(5) + 0.5, (4, 1)).astype(np.float32)


def with_cell(z: np.ndarray, row: int, col: int, height_m: float) -> np.ndarray:
    out = z.copy()
    out[row, col] = height_m
    return out


def refusal(z, state=None, *, margin_m=100.0, floor_m=10.0, share=0.5):
    return p.survey_refusal(
        z, state, margin_m=margin_m, spike_floor_m=floor_m, min_reference_share=share
    )


# --- height bounds ------------------------------------------------------------------------
def test_bounds_are_the_states_known_range_plus_the_margin():
    state = np.array([[NAN, 400.0], [410.5, NAN]], np.float32)
    assert p.height_bounds_m(state, margin_m=100.0) == (300.0, 510.5)


def test_bounds_never_reach_beyond_twelve_kilometres():
    state = np.array([[-11_950.0, 11_990.0]], np.float32)
    assert p.height_bounds_m(state, margin_m=100.0) == (-12_000.0, 12_000.0)
    assert p.height_bounds_m(None, margin_m=100.0) == (-12_000.0, 12_000.0)
    assert p.height_bounds_m(np.full((2, 2), NAN), margin_m=5.0) == (-12_000.0, 12_000.0)


def test_a_float32_cell_near_its_maximum_is_outside_the_bounds_with_its_figure():
    z = with_cell(ramp(), 1, 2, 3e38)
    got = p.outside_bounds(z, -99.5, 104.5)
    assert got is not None and got.rule == "height bounds"
    assert got.detail == (
        "cell (1, 2) at 3.0e+38 m lies 3.0e+38 m above the plausible heights "
        "-99.500 .. 104.500 m (1 cell outside)"
    )


def test_the_cell_furthest_outside_is_named_and_all_are_counted():
    z = np.array([[0.0, -150.0, 120.0], [NAN, 5.0, 130.0]], np.float32)
    got = p.outside_bounds(z, -100.0, 110.0)
    assert got is not None
    assert got.detail == (
        "cell (0, 1) at -150.000 m lies 50.000 m below the plausible heights "
        "-100.000 .. 110.000 m (3 cells outside)"
    )


def test_heights_on_the_bounds_pass():
    z = np.array([[-100.0, 110.0]], np.float32)
    assert p.outside_bounds(z, -100.0, 110.0) is None


# --- spikes -------------------------------------------------------------------------------
def test_the_median_step_counts_adjacent_known_pairs_only():
    # 16 steps of 1 m along x, 15 of 0 m along y: the median is 1 m
    assert p.median_step_m(ramp()) == 1.0
    z = np.array([[0.0, 2.0, NAN], [0.0, 4.0, 7.0]])
    # pairs: (0,2)=2, (4,7)=3 along x; (0,0)=0, (2,4)=2 along y -> median of 0, 2, 2, 3
    assert p.median_step_m(z) == 2.0
    assert p.median_step_m(np.array([[1.0, NAN], [NAN, 2.0]])) == 0.0


def test_a_lone_high_cell_on_flat_ground_is_a_spike_beyond_the_floor():
    z = with_cell(np.zeros((5, 5), np.float32), 2, 2, 10.5)
    spike = p.worst_spike(z, floor_m=10.0)
    assert spike == p.Spike(2, 2, 10.5, 10.5, 0.0, 8, 10.0, 0.0, 1)
    assert p.worst_spike(with_cell(z, 2, 2, 10.0), floor_m=10.0) is None


def test_the_limit_scales_with_the_median_step_of_steep_ground():
    # the ramp's median step is 1 m: the limit is max(10 m, 20 x 1 m) = 20 m
    z = with_cell(ramp(), 1, 2, 3.5 + 20.0)  # its neighbours reach 3.5 m
    assert p.worst_spike(z, floor_m=10.0) is None
    spike = p.worst_spike(with_cell(ramp(), 1, 2, 3.5 + 20.5), floor_m=10.0)
    assert spike is not None and (spike.excess_m, spike.limit_m, spike.step_m) == (20.5, 20.0, 1.0)


def test_a_lone_low_cell_is_a_spike_below_its_lowest_neighbour():
    z = with_cell(ramp(), 2, 3, -40.0)
    got = p.spike_refusal(z, floor_m=10.0)
    assert got is not None and got.rule == "spike"
    assert got.detail == (
        "cell (2, 3) at -40.000 m stands 42.500 m below the lowest of its 8 known neighbours "
        "(2.500 m), beyond the limit of 20.000 m (the larger of 10.000 m and 20 x the survey's "
        "median step of 1.000 m between neighbouring cells; 1 cell beyond it)"
    )


def test_the_corner_of_a_tall_block_is_not_a_spike():
    z = np.zeros((6, 6), np.float32)
    z[:3, :3] = 30.0  # a 30 m block: its corner cell (2, 2) has 3 neighbours on the block
    assert p.worst_spike(z, floor_m=10.0) is None


def test_a_cell_with_no_known_neighbour_is_not_judged():
    z = np.full((3, 3), NAN, np.float32)
    z[1, 1] = 5000.0
    assert p.worst_spike(z, floor_m=10.0) is None


def test_a_3e38_cell_is_a_spike_without_overflow():
    spike = p.worst_spike(with_cell(ramp(), 0, 0, 3e38), floor_m=10.0)
    assert spike is not None and (spike.row, spike.col, spike.neighbours) == (0, 0, 3)
    assert spike.excess_m == pytest.approx(3e38, rel=1e-6) and np.isfinite(spike.excess_m)


def test_blocks_of_rows_see_their_neighbours_across_the_block_edge(monkeypatch):
    monkeypatch.setattr(p, "BLOCK_ROWS", 2)
    z = np.zeros((5, 5), np.float32)
    z[1, 2] = z[2, 2] = 30.0  # a 2-cell post across the edge of blocks 0-1 and 2-3
    assert p.worst_spike(z, floor_m=10.0) is None
    z[4, 0], z[0, 4] = 12.0, -25.0  # a spike in the last block, a deeper one in the first
    spike = p.worst_spike(z, floor_m=10.0)
    assert spike == p.Spike(0, 4, -25.0, 25.0, 0.0, 3, 10.0, 0.0, 2)


def test_the_median_step_of_a_large_grid_reads_every_kth_row(monkeypatch):
    monkeypatch.setattr(p, "MEDIAN_SAMPLE_CELLS", 10)
    # rows 0 and 2: 8 steps of 1 m along them; rows 1-0 and 3-2: 10 steps of 0 m
    assert p.median_step_m(ramp()) == 0.0


# --- reference coverage -------------------------------------------------------------------
def test_an_all_unknown_map_cannot_be_a_reference_even_with_no_minimum():
    got = p.reference_coverage(np.full((4, 5), NAN), min_share=0.0)
    assert got is not None and got.detail == (
        "the map knows 0 of the site's 20 cells (0.0%), below the 0.0% a reference must know "
        "(as a reference it would refuse every later survey for too little overlap)"
    )


def test_a_map_knowing_half_the_site_may_be_a_reference_one_cell_less_not():
    z = ramp().astype(np.float64)
    z.ravel()[10:] = NAN  # 10 of 20 known
    assert p.reference_coverage(z, min_share=0.5) is None
    z.ravel()[9] = NAN
    got = p.reference_coverage(z, min_share=0.5)
    assert got is not None and "knows 9 of the site's 20 cells (45.0%)" in got.detail


# --- the rules together -------------------------------------------------------------------
def test_a_plausible_survey_passes_every_rule():
    assert refusal(ramp()) is None
    assert refusal(ramp() + 1.0, ramp()) is None


def test_a_survey_onto_a_state_is_bounded_by_it_and_a_new_reference_by_the_earth_alone():
    far = ramp() + 150.0
    got = refusal(far, ramp())
    assert str(got) == (
        "height bounds: cell (0, 4) at 154.500 m lies 50.000 m above the plausible heights "
        "-99.500 .. 104.500 m (20 cells outside)"
    )
    assert refusal(far, None) is None  # a new reference may move the datum
    got = refusal(np.full((4, 5), 1e30, np.float32), None)
    assert got is not None and got.rule == "height bounds" and "1.0e+30 m" in got.detail


def test_bounds_come_first_then_spikes_then_coverage():
    z = with_cell(ramp(), 1, 1, 5000.0)
    assert refusal(z).rule == "spike"
    z.ravel()[8:] = NAN  # 8 of 20 known
    assert refusal(z).rule == "spike"
    assert refusal(with_cell(z, 1, 1, 1.5)).rule == "reference coverage"
    assert refusal(with_cell(z, 1, 1, 1.5), ramp()) is None  # fused onto a state: no minimum
    assert refusal(with_cell(z, 1, 1, 13_000.0)).rule == "height bounds"


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda: p.height_bounds_m(None, margin_m=-1.0), "margin_m must be >= 0, got -1.0"),
        (lambda: p.worst_spike(ramp(), floor_m=0.0), "floor_m must be > 0, got 0.0"),
        (lambda: p.reference_coverage(ramp(), min_share=1.5), "min_share must lie in 0..1"),
    ],
)
def test_options_out_of_range_are_named(call, message):
    with pytest.raises(ValueError, match=message.replace(".", r"\.")):
        call()
