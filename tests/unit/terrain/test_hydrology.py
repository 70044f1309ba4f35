"""Water on a height field: analytic cases (a tilted plane, a box pit, a paraboloid bowl)."""

import math

import numpy as np
import pytest

from embank.terrain.elevation_map import ElevationMap
from embank.terrain.frame import MapFrame
from embank.terrain.hydrology import d8_receivers, flow_accumulation, ponds, surface_flow


def plane(rows=6, cols=8, res=0.5):
    frame = MapFrame(0.0, 0.0, res, rows, cols)
    return ElevationMap.from_function(frame, lambda x, y: 10.0 + 0.1 * x + 0.0 * y)


def test_tilted_plane_has_no_ponds_and_drains_to_its_low_edge():
    flow = surface_flow(plane())
    assert np.array_equal(flow.filled_m, plane().z_m.astype(np.float64))
    assert np.all(flow.depth_m == 0.0)
    # every cell drains straight west: the column of cell c carries 8 - c cells
    assert np.array_equal(flow.accumulation_cells, np.tile(np.arange(8, 0, -1.0), (6, 1)))
    rows, cols = np.unravel_index(flow.outlets, (6, 8))
    assert sorted(rows.tolist()) == list(range(6)) and set(cols.tolist()) == {0}
    found, labels = ponds(flow)
    assert found == [] and not labels.any()


def test_d8_receiver_is_the_steepest_lower_neighbour_with_diagonals_at_sqrt2():
    z = np.array([[5.0, 5.0, 5.0], [5.0, 4.0, 3.2], [5.0, 5.0, 2.5]])
    rec = d8_receivers(z)
    # centre: east drops 0.8 / 1, south-east 1.5 / sqrt(2) = 1.06: south-east wins
    assert rec[4] == 8
    assert rec[5] == 8 and rec[8] == -1


def test_box_pit_holds_its_prism_volume_and_depth():
    frame = MapFrame(0.0, 0.0, 0.25, 20, 20)
    z = np.full(frame.shape, 3.0)
    z[5:9, 6:13] = 2.5  # 4 x 7 cells, 0.5 m deep
    flow = surface_flow(ElevationMap(frame, z))
    found, labels = ponds(flow)
    assert len(found) == 1
    assert found[0].cells == 28 and found[0].max_depth_m == 0.5
    assert found[0].volume_m3 == pytest.approx(28 * 0.0625 * 0.5, abs=1e-12)
    assert np.array_equal(labels > 0, z < 3.0)
    assert np.array_equal(flow.filled_m, np.full(frame.shape, 3.0))


def test_paraboloid_bowl_holds_its_analytic_volume():
    # z = a r^2 up to the rim height H: volume pi H R^2 / 2 with R^2 = H / a
    a, rim = 0.04, 1.0
    frame = MapFrame(-6.0, -6.0, 0.05, 240, 240)
    bowl = ElevationMap.from_function(frame, lambda x, y: np.minimum(a * (x * x + y * y), rim))
    found, _ = ponds(surface_flow(bowl))
    analytic = math.pi * rim * (rim / a) / 2  # 39.2699 m3
    z = bowl.z_m.astype(np.float64)
    grid_sum = float(((rim - z)[z < rim]).sum() * frame.cell_area_m2)
    assert len(found) == 1
    assert found[0].volume_m3 == pytest.approx(grid_sum, rel=1e-12)
    assert found[0].volume_m3 == pytest.approx(analytic, rel=1e-4)


def test_lake_spills_over_its_lowest_saddle_into_the_next_basin():
    # two pits: the west one spills at 2.0 into the east one, which spills at 1.5 towards
    # the outlet on the south edge (row 3 is the frame edge, so it is a way out)
    z = np.array(
        [
            [3.0, 3.0, 3.0, 3.0, 3.0, 3.0, 3.0],
            [3.0, 1.0, 2.0, 0.5, 0.8, 1.0, 3.0],
            [3.0, 3.0, 3.0, 3.0, 3.0, 1.5, 3.0],
            [3.0, 3.0, 3.0, 3.0, 3.0, 1.4, 3.0],
        ]
    )
    flow = surface_flow(ElevationMap(MapFrame(0.0, 0.0, 1.0, 4, 7), z))
    expected = z.astype(np.float32).astype(np.float64)  # maps hold float32
    expected[1, 1] = 2.0
    expected[1, 3:6] = 1.5
    assert np.array_equal(flow.filled_m, expected)
    cell, path = 1 * 7 + 1, []
    while cell >= 0:
        path.append(cell)
        cell = flow.receiver[cell]
    assert path[-1] == 3 * 7 + 5 and flow.outlets[0] == 3 * 7 + 5
    assert flow.accumulation_cells[3, 5] > 6


def test_unknown_cells_carry_no_flow_and_their_neighbours_are_ways_out():
    z = np.full((5, 5), 2.0)
    z[2, 2] = np.nan
    z[1:4, 1:4] = np.where(np.isnan(z[1:4, 1:4]), np.nan, 1.0)
    flow = surface_flow(ElevationMap(MapFrame(0.0, 0.0, 1.0, 5, 5), z))
    assert np.isnan(flow.filled_m[2, 2]) and flow.accumulation_cells[2, 2] == 0
    assert np.nanmax(flow.depth_m) == 0.0  # the ring next to the hole drains into it


def test_flow_accumulation_sums_weights_along_a_forest():
    receiver = np.array([1, 2, -1, 2, 3])
    assert flow_accumulation(receiver, np.ones(5)).tolist() == [1, 2, 5, 2, 1]


def test_ponds_refuse_negative_thresholds():
    flow = surface_flow(plane())
    with pytest.raises(ValueError, match="min_depth_m"):
        ponds(flow, min_depth_m=-1)


def test_a_map_without_known_cells_holds_no_water():
    flow = surface_flow(ElevationMap.filled(MapFrame(0.0, 0.0, 1.0, 3, 4)))
    assert np.isnan(flow.filled_m).all() and flow.outlets.size == 0
    assert not flow.accumulation_cells.any() and ponds(flow)[0] == []


def rough_map_with_holes(seed=5, rows=60, cols=70):
    """Noise on a slope (many pits and flats), a survey hole and scattered unknown cells."""
    rng = np.random.default_rng(seed)
    frame = MapFrame(0.0, 0.0, 0.1, rows, cols)
    z = (0.02 * np.arange(cols)[None, :] + rng.normal(0.0, 0.05, (rows, cols))).astype(np.float32)
    z[np.round(z, 1) == 0.3] = np.float32(0.3)  # flats
    z[20:28, 30:41] = np.nan
    z[rng.random((rows, cols)) < 0.01] = np.nan
    return ElevationMap(frame, z)


def test_every_cell_of_a_basin_reaches_its_sink_by_its_receivers():
    from embank.terrain.hydrology import _basins

    surface = rough_map_with_holes()
    rec = d8_receivers(surface.z_m)
    known = ~np.isnan(surface.z_m)
    basin, sinks = _basins(rec, known)
    assert sinks.size > 20  # the noise makes many pits
    for cell in range(rec.size):  # follow each path one step at a time
        if not known.ravel()[cell]:
            assert basin[cell] == -1
            continue
        end = cell
        while rec[end] >= 0:
            end = rec[end]
        assert sinks[basin[cell]] == end


def test_float32_heights_give_the_receivers_of_their_float64_copy():
    surface = rough_map_with_holes(seed=9)
    assert surface.z_m.dtype == np.float32
    assert np.array_equal(d8_receivers(surface.z_m), d8_receivers(surface.z_m.astype(np.float64)))


def test_filled_surface_is_the_fill_of_surface_flow_bit_for_bit():
    from embank.terrain.hydrology import filled_surface

    surface = rough_map_with_holes(seed=11)
    flow, filled = surface_flow(surface), filled_surface(surface)
    assert np.nanmax(flow.depth_m) > 0.05  # there is water to fill
    assert np.array_equal(filled.filled_m, flow.filled_m, equal_nan=True)
    assert np.array_equal(filled.depth_m, flow.depth_m, equal_nan=True)
    a, labels_a = ponds(flow, min_depth_m=0.01)
    b, labels_b = ponds(filled, min_depth_m=0.01)
    assert a == b and np.array_equal(labels_a, labels_b)


def test_the_float32_fill_is_the_float64_fill_bit_for_bit():
    """The fill runs on the map's float32 heights: every water level is the height of some
    cell, so the filled surface is exactly what float64 arithmetic gives, near 0 m and below
    it too (where a float32 depth would round: depth_m stays float64, exact)."""
    from embank.terrain.hydrology import _basins, _border_cells, _water_levels, d8_receivers

    rng = np.random.default_rng(3)
    frame = MapFrame(0.0, 0.0, 0.1, 90, 110)
    for offset_m in (450.0, 0.0, -0.3):
        z = 0.5 * np.sin(np.arange(90)[:, None] / 7.0) * np.cos(np.arange(110)[None, :] / 5.0)
        z = (z + offset_m + rng.normal(0.0, 0.01, z.shape)).astype(np.float32)
        z[40:43, 50:60] = np.nan  # a survey hole
        surface = ElevationMap(frame, z)
        flow = surface_flow(surface)
        assert flow.filled_m.dtype == np.float32 and flow.depth_m.dtype == np.float64
        z64 = z.astype(np.float64)
        known = ~np.isnan(z64)
        basin, sinks = _basins(d8_receivers(z), known)
        level = _water_levels(z64, known, _border_cells(known), basin, sinks)[0]
        level = np.r_[level, np.nan]
        filled64 = np.where(known, np.fmax(z64, level[basin.reshape(z.shape)]), np.nan)
        assert np.array_equal(flow.filled_m.astype(np.float64), filled64, equal_nan=True)
        assert np.array_equal(flow.depth_m, filled64 - z64, equal_nan=True)
        assert np.nansum(flow.depth_m) > 0.1  # the noise holds water
