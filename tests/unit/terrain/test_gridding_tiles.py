"""terrain.gridding_tiles: a tiled survey binned per tile and map chunk equals PointGridder."""

from __future__ import annotations

import numpy as np
import pytest

from embank.terrain.errors import GriddingError
from embank.terrain.frame import MapFrame
from embank.terrain.gridding import STATISTICS, PointGridder
from embank.terrain.gridding_tiles import (
    GridOptions,
    MapChunks,
    chunk_values,
    first_inside_height,
    tile_partials,
)

FRAME = MapFrame(2_683_000.0, 1_247_000.0, 0.5, 40, 56, "EPSG:2056")  # 3 x 4 chunks of 16


def _survey(seed: int = 5):
    """Three tiles, given as the chunks a gridder reads; tile edges off the cell lines."""
    rng = np.random.default_rng(seed)
    n = 20_000
    x = FRAME.origin_x_m + rng.uniform(-1.0, FRAME.length_x_m, n)  # some west of the frame
    y = FRAME.origin_y_m + rng.uniform(0.0, FRAME.length_y_m, n)
    z = 451.0 + 0.01 * (x - FRAME.origin_x_m) + rng.normal(0.0, 0.01, n)
    z[rng.random(n) < 0.2] += 0.8
    xyz = np.column_stack([x, y, z])
    edges = FRAME.origin_x_m + np.array([-2.0, 9.37, 17.9, 30.0])
    tiles = [xyz[(x >= lo) & (x < hi)] for lo, hi in zip(edges[:-1], edges[1:], strict=True)]
    return [[tile[i : i + 1_777] for i in range(0, len(tile), 1_777)] for tile in tiles]


@pytest.mark.parametrize("stat", STATISTICS)
def test_tiles_binned_per_chunk_give_the_gridders_bits(stat):
    tiles = _survey()
    gridder = PointGridder(FRAME, stat=stat, points_crs="EPSG:2056")
    for tile in tiles:
        for chunk in tile:
            gridder.add(chunk)
    expected = gridder.finish()
    layout, options = MapChunks(FRAME, 16), GridOptions(stat)
    z_ref = first_inside_height(tiles[0], FRAME, points_crs="EPSG:2056")
    partials = [
        tile_partials(t, layout, options, z_ref_m=z_ref, points_crs="EPSG:2056") for t in tiles
    ]
    z = np.full(FRAME.shape, -1.0, np.float32)
    with_points = 0
    for chunk in range(layout.chunk_count):
        heights = chunk_values(
            chunk, [p.of_chunk(chunk) for p in partials], layout, options, z_ref_m=z_ref
        )
        row0, row1, col0, col1 = layout.window(chunk)
        z[row0:row1, col0:col1] = heights.z_m
        with_points += heights.cells_with_points
    assert np.array_equal(z, expected.z_m, equal_nan=True)
    summary = gridder.summary()
    assert with_points == summary.cells_with_points
    assert sum(p.points_outside for p in partials) == summary.points_outside > 0


def test_chunks_are_numbered_row_major_from_the_south_west_and_cropped_at_the_edges():
    layout = MapChunks(FRAME, 16)
    assert (layout.chunk_rows, layout.chunk_cols, layout.chunk_count) == (3, 4, 12)
    assert layout.window(0) == (0, 16, 0, 16)
    assert layout.window(5) == (16, 32, 16, 32)
    assert layout.window(11) == (32, 40, 48, 56)
    chunk, local = layout.split(np.array([0, 17 * 56 + 18, 39 * 56 + 55]))
    assert chunk.tolist() == [0, 5, 11] and local.tolist() == [0, 1 * 16 + 2, 7 * 16 + 7]


def test_a_box_touches_its_chunks_with_one_cell_of_margin():
    layout = MapChunks(FRAME, 16)
    x0, y0 = FRAME.origin_x_m, FRAME.origin_y_m
    assert layout.chunks_of_box((x0 + 1.0, y0 + 1.0, x0 + 7.0, y0 + 7.0)) == [0]
    # 7.75 m is cell 15, its margin cell 16 is in the next chunk east and north
    assert layout.chunks_of_box((x0 + 1.0, y0 + 1.0, x0 + 7.75, y0 + 7.75)) == [0, 1, 4, 5]
    assert layout.chunks_of_box((x0 - 9.0, y0, x0 - 1.0, y0 + 1.0)) == []


def test_bad_chunk_sizes_and_keyed_stats_without_a_reference_are_refused():
    with pytest.raises(GriddingError, match="power of two"):
        MapChunks(FRAME, 48)
    with pytest.raises(GriddingError, match="z_ref_m"):
        tile_partials([np.zeros((1, 3))], MapChunks(FRAME, 16), GridOptions("median"))
    with pytest.raises(GriddingError, match="stat must be one of"):
        GridOptions("mode")
