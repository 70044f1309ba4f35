"""terrain.hydrology.catchment_flow: the water that reaches a target, routed on a block of
the map, is the water that reaches it on the whole map."""

from __future__ import annotations

import numpy as np
import pytest

from embank.terrain.elevation_map import ElevationMap
from embank.terrain.frame import MapFrame
from embank.terrain.hydrology import (
    catchment_flow,
    descent_end,
    reaches,
    surface_flow,
    upstream_of,
)

FRAME = MapFrame(0.0, 0.0, 0.5, 200, 240)


def wavy_site() -> ElevationMap:
    """A slope (1 % east, 0.4 % north) with waves of 0.3 m: pits, ridges and saddles."""
    return ElevationMap.from_function(
        FRAME, lambda x, y: 0.01 * x + 0.004 * y + 0.3 * np.sin(x / 7.0) * np.cos(y / 9.0)
    )


@pytest.mark.parametrize("corner", [(100, 30), (40, 200), (150, 120), (20, 20)])
@pytest.mark.parametrize("margin_cells", [1, 2, 8])
def test_the_block_holds_the_whole_maps_catchment_of_the_target(corner, margin_cells):
    site = wavy_site()
    target = np.zeros(FRAME.shape, dtype=bool)
    target[corner[0] : corner[0] + 6, corner[1] : corner[1] + 6] = True
    (rows, cols), flow = catchment_flow(site, target, margin_cells=margin_cells)
    whole = upstream_of(surface_flow(site).receiver, target.ravel()).reshape(FRAME.shape)
    block = upstream_of(flow.receiver, target[rows, cols].ravel()).reshape(flow.frame.shape)
    assert whole[rows, cols].sum() == whole.sum()  # none of it outside the block
    assert np.array_equal(block, whole[rows, cols])
    assert flow.frame.shape == (rows.stop - rows.start, cols.stop - cols.start)


def test_the_block_grows_past_its_first_guess_where_water_comes_from_beyond_it():
    """The guess on 8 x 8 blocks ends at row 16; the catchment reaches down to row 10."""
    site = wavy_site()
    target = np.zeros(FRAME.shape, dtype=bool)
    target[40:46, 200:206] = True
    (rows, cols), _ = catchment_flow(site, target, margin_cells=1)
    assert rows == slice(0, 64) and cols == slice(199, 240)


def test_steepest_descent_ends_at_the_lowest_edge_cell_of_a_plane():
    plane = ElevationMap.from_function(MapFrame(0.0, 0.0, 1.0, 5, 6), lambda x, y: x + 0.1 * y)
    assert descent_end(plane, 4 * 6 + 5) == 0  # from the north-east corner to the south-west


def test_walking_from_start_cells_answers_as_the_upstream_cells_of_the_whole_map():
    """reaches (walkers from a few cells, merging where their paths meet) says for each start
    cell what upstream_of says of it, on a map whose paths wind through filled pits."""
    flow = surface_flow(wavy_site())
    target = np.zeros(FRAME.shape, dtype=bool)
    target[100:106, 30:36] = True
    upstream = upstream_of(flow.receiver, target.ravel())
    grid = np.arange(FRAME.rows * FRAME.cols).reshape(FRAME.shape)
    starts = np.r_[
        grid[0], grid[-1], grid[:, 0], grid[:, -1], grid[100:106, 30], grid[::7, 3::11].ravel()
    ]
    found = reaches(flow.receiver, target.ravel(), starts)
    assert np.array_equal(found, upstream[starts])
    assert 0 < found.sum() < found.size  # some of them drain into the target, some do not
    assert not reaches(flow.receiver, target.ravel(), np.empty(0, dtype=np.int64)).size


def test_each_step_of_the_descent_is_the_d8_receiver():
    """The descent steps cell by cell as d8_receivers routes, holes and the map's edge too."""
    from embank.terrain.hydrology import _steepest_neighbour, d8_receivers

    rng = np.random.default_rng(5)
    z = (wavy_site().z_m + rng.normal(0.0, 0.01, FRAME.shape)).astype(np.float32)
    z[50:55, 60:70] = np.nan
    receiver = d8_receivers(z)
    for cell in rng.choice(z.size, 3000, replace=False).tolist() + [0, z.size - 1]:
        step = _steepest_neighbour(z, *divmod(cell, FRAME.cols))
        assert (-1 if step is None else step[0] * FRAME.cols + step[1]) == receiver[cell]
