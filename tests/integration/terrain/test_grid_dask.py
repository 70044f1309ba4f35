"""Gridding a tiled survey on Dask (issue 33.3): the same bits as in one process, into a COG.

A survey of 5 LAZ tiles in EPSG:2056 (7-digit coordinates, centimetre noise, vegetation
above the ground and a hole with no points); tile edges cut through cells, so cells take
points from two tiles. The cluster is a LocalCluster of 2 single-threaded workers in this
process (TCP, so the command line can reach it by its address).
"""

from __future__ import annotations

import numpy as np
import pytest

from embank.cli import main
from embank.terrain.gridding_tiles import GridOptions
from embank.terrain.io import read_map
from embank.terrain.io.errors import CorruptFileError, MissingExtraError
from embank.terrain.io.gridding_dask import dask_client, grid_tiles_on_dask
from embank.terrain.io.las import write_las
from embank.terrain.io.tiles import grid_tiles, open_tiles

X0, Y0 = 2_683_000.0, 1_247_000.0
HOLE_XY, HOLE_R_M = (X0 + 31.0, Y0 + 21.0), 3.0
RESOLUTION_M = 0.25
CHUNK_CELLS = 64  # 240 x 160 cells: 4 x 3 chunks
COG_BLOCK_CELLS = 128  # the COG's tiles: overviews down to one tile
CHUNK_POINTS = 20_011  # several reads per tile, as the one-process gridder gets them


@pytest.fixture(scope="module")
def tiles(tmp_path_factory):
    folder = tmp_path_factory.mktemp("tiles")
    rng = np.random.default_rng(33)
    n = 250_000
    x = X0 + rng.uniform(0.0, 60.0, n)
    y = Y0 + rng.uniform(0.0, 40.0, n)
    z = 452.0 + 0.03 * (x - X0) - 0.02 * (y - Y0) + rng.normal(0.0, 0.01, n)
    plants = rng.random(n) < 0.15
    z[plants] += rng.uniform(0.3, 1.5, int(plants.sum()))
    keep = np.hypot(x - HOLE_XY[0], y - HOLE_XY[1]) > HOLE_R_M
    xyz = np.column_stack([x, y, z])[keep]
    # 3 columns of tiles, the east column split north and south: edges off the cell lines
    boxes = [(0, 17.13, 0, 40), (17.13, 38.71, 0, 40), (38.71, 60, 0, 23.3), (38.71, 60, 23.3, 40)]
    paths = []
    for i, (x_lo, x_hi, y_lo, y_hi) in enumerate(boxes):
        inside = (xyz[:, 0] >= X0 + x_lo) & (xyz[:, 0] < X0 + x_hi)
        inside &= (xyz[:, 1] >= Y0 + y_lo) & (xyz[:, 1] < Y0 + y_hi)
        part = xyz[inside]
        if i == 0:  # the west column in two files of interleaved points
            paths.append(str(write_las(folder / "a0.laz", part[::2], crs="EPSG:2056")))
            part = part[1::2]
        paths.append(str(write_las(folder / f"a{i + 1}.laz", part, crs="EPSG:2056")))
    return paths


@pytest.fixture(scope="module")
def client():
    from distributed import Client, LocalCluster

    with (
        LocalCluster(
            n_workers=2,
            threads_per_worker=1,
            processes=False,
            protocol="tcp://",
            host="127.0.0.1",
            dashboard_address=None,
        ) as cluster,
        Client(cluster) as dask,
    ):
        yield dask


@pytest.mark.parametrize("stat", ["mean", "lowest-cluster"])
def test_dask_grids_the_tiles_to_the_bits_of_one_process(tiles, client, tmp_path, stat):
    options = GridOptions(stat)
    survey = open_tiles(tiles)
    frame = survey.frame(resolution_m=RESOLUTION_M)
    expected, expected_summary = grid_tiles(survey, frame, options, chunk_points=CHUNK_POINTS)
    cog = tmp_path / "map.tif"
    frame_out, summary = grid_tiles_on_dask(
        client,
        tiles,
        cog,
        resolution_m=RESOLUTION_M,
        options=options,
        chunk_cells=CHUNK_CELLS,
        chunk_points=CHUNK_POINTS,
    )
    got = read_map(cog)
    assert frame_out == frame and got.frame == frame
    assert np.array_equal(got.z_m, expected.z_m, equal_nan=True)
    assert summary == expected_summary and summary.points_read == survey.point_count
    # the hole has no heights, the ground around it has
    row, col = frame.index_of(*HOLE_XY)
    assert np.isnan(got.z_m[int(row), int(col)])
    assert summary.cells_with_data > frame.cell_count // 2
    assert not (tmp_path / ".map.tif.partial.tif").exists()


def test_the_map_is_a_tiled_cog_with_overviews_in_epsg_2056(tiles, client, tmp_path):
    import rasterio

    cog = tmp_path / "map.tif"
    grid_tiles_on_dask(
        client,
        tiles,
        cog,
        resolution_m=RESOLUTION_M,
        options=GridOptions("min"),
        chunk_cells=CHUNK_CELLS,
        cog_block_cells=COG_BLOCK_CELLS,
    )
    with rasterio.open(cog) as src:
        assert src.tags(ns="IMAGE_STRUCTURE")["LAYOUT"] == "COG"
        assert src.profile["tiled"] and src.block_shapes == [(COG_BLOCK_CELLS, COG_BLOCK_CELLS)]
        assert src.overviews(1) == [2]  # 120 x 80 cells fit one tile
        assert src.crs.to_epsg() == 2056 and np.isnan(src.nodata)
        overview = src.read(1, out_shape=(src.height // 2, src.width // 2))
    assert np.isfinite(overview).mean() > 0.9


def test_the_command_grids_tiles_on_a_scheduler_as_in_one_process(tiles, client, tmp_path, capsys):
    common = ["grid", *tiles, "--resolution", str(RESOLUTION_M), "--chunk-points", "20011", "-q"]
    assert main([*common, "-o", str(tmp_path / "one.tif")]) == 0
    on_dask = [*common, "-o", str(tmp_path / "dask.tif"), "--chunk-cells", str(CHUNK_CELLS)]
    assert main([*on_dask, "--dask", client.scheduler.address]) == 0
    out = capsys.readouterr().out
    assert f"points read:      {open_tiles(tiles).point_count:,} (0 outside" in out
    one, dask = read_map(tmp_path / "one.tif"), read_map(tmp_path / "dask.tif")
    assert one.frame == dask.frame and np.array_equal(one.z_m, dask.z_m, equal_nan=True)


def test_without_dask_installed_the_error_names_the_extra(tiles, tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(__import__("sys").modules, "distributed", None)  # import fails
    with pytest.raises(MissingExtraError, match=r"pip install 'embank\[dask\]'"), dask_client():
        pass
    argv = ["grid", *tiles, "--resolution", "1", "-o", str(tmp_path / "m.tif"), "--dask"]
    assert main(argv) == 2
    assert "embank[dask]" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_tiles_in_two_crss_are_refused_naming_both(tiles, tmp_path):
    other = write_las(
        tmp_path / "lv03.laz", np.array([[683_000.0, 247_000.0, 450.0]]), crs="EPSG:21781"
    )
    with pytest.raises(CorruptFileError, match="EPSG:2056.*lv03.laz EPSG:21781"):
        open_tiles([tiles[0], str(other)])
