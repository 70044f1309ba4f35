"""A tiled survey gridded on a dask.distributed cluster into a Cloud-Optimized GeoTIFF.

Each tile is read and binned by one task on a worker (terrain.gridding_tiles.tile_partials);
each map chunk's heights are one task over the partials of the tiles touching it
(chunk_values), so the cluster holds the partials of the tiles whose chunks still wait
for a later tile (about a row of tiles when they come in row order), never the survey.
This process reads the tiles' headers (the frame), schedules, and writes each chunk into
the COG as it arrives (terrain.io.cog). The heights equal terrain.io.tiles.
grid_tiles on the same tiles, bit for bit (see terrain.gridding_tiles for why).

Tasks are submitted tile by tile, each chunk's task right after the last tile it needs, so
the scheduler (which runs earlier submissions first) finishes and frees chunks while later
tiles are read. Workers must see the tile paths (a shared file system on a real cluster).
dask.distributed is the optional extra 'dask', imported only here.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass

from embank.terrain.frame import DEFAULT_MAX_CELLS, MapFrame
from embank.terrain.gridding import GridSummary
from embank.terrain.gridding_tiles import (
    DEFAULT_CHUNK_CELLS,
    ChunkHeights,
    GridOptions,
    MapChunks,
    TilePartials,
    chunk_values,
    first_inside_height,
    tile_partials,
)
from embank.terrain.io.cog import CogWriter
from embank.terrain.io.errors import CorruptFileError, MissingExtraError
from embank.terrain.io.point_source import DEFAULT_CHUNK_POINTS
from embank.terrain.io.points import open_points
from embank.terrain.io.tiles import open_tiles
from embank.terrain.reproject import Reprojection

_EXTRA = "gridding on Dask needs dask.distributed: pip install 'embank[dask]'"


@dataclass(frozen=True)
class _Job:
    """What every task needs besides its tile or chunk (small; sent with each task)."""

    layout: MapChunks
    options: GridOptions
    points_crs: str | None
    z_ref_m: float | None
    chunk_points: int


@contextlib.contextmanager
def dask_client(scheduler: str | None = None, *, n_workers: int | None = None) -> Iterator:
    """A distributed Client: of the scheduler at that address, or of a LocalCluster of
    n_workers single-threaded worker processes (default: one per core) when None."""
    try:
        from distributed import Client, LocalCluster
    except ImportError as exc:
        raise MissingExtraError(_EXTRA) from exc
    if scheduler is not None:
        with Client(scheduler) as client:
            yield client
        return
    workers = n_workers if n_workers is not None else os.cpu_count() or 1
    with (
        LocalCluster(n_workers=workers, threads_per_worker=1, dashboard_address=None) as cluster,
        Client(cluster) as client,
    ):
        yield client


def grid_tiles_on_dask(
    client,
    paths: Sequence[str | os.PathLike],
    output: str | os.PathLike,
    *,
    resolution_m: float,
    options: GridOptions | None = None,
    crs: str | None = None,
    max_cells: int = DEFAULT_MAX_CELLS,
    chunk_cells: int = DEFAULT_CHUNK_CELLS,
    chunk_points: int = DEFAULT_CHUNK_POINTS,
    cog_block_cells: int = 512,
    progress: Callable[[int], None] | None = None,
) -> tuple[MapFrame, GridSummary]:
    """Grid the tiles (in the order given) on the client's cluster into the COG output.

    The frame covers the tiles' header bounds at resolution_m (in crs, default the tiles');
    chunk_cells is the map chunk's side; chunk_points the points a worker reads at a time
    (PointGridder's chunks: the same bits need the same chunks); cog_block_cells the COG's
    tile size (GDAL's COG driver takes 128 and more).
    progress gets the points of each tile when it is binned.
    """
    from distributed import as_completed

    options = options if options is not None else GridOptions()
    survey = open_tiles(paths)
    frame = survey.frame(resolution_m=resolution_m, crs=crs, max_cells=max_cells)
    layout = MapChunks(frame, chunk_cells)
    job = _Job(layout, options, survey.crs, None, int(chunk_points))
    if options.keyed:
        job = _Job(
            layout, options, survey.crs, _first_height(client, survey.paths, job), job.chunk_points
        )
    reprojection = Reprojection(survey.crs, frame.crs)
    planned = [layout.chunks_of_box(reprojection.bounds(box)) for box in survey.tile_bounds()]
    last_tile = {chunk: i for i, chunks in enumerate(planned) for chunk in chunks}
    metas, chunk_futures = [], []
    tiles: dict[int, object] = {}
    for i, path in enumerate(survey.paths):
        tiles[i] = client.submit(_bin_tile, path, job, pure=False)
        metas.append(client.submit(_meta, tiles[i], pure=False))
        for chunk in sorted(c for c in planned[i] if last_tile[c] == i):
            needs = [t for t in range(i + 1) if chunk in planned[t]]
            parts = [client.submit(_parts_of, tiles[t], chunk, pure=False) for t in needs]
            chunk_futures.append(client.submit(_heights, chunk, job, *parts, pure=False))
    tiles.clear()  # the workers free a tile's partials once its chunks have them
    counts = [0, 0]  # cells with points, cells with data
    meta_of = {future.key: i for i, future in enumerate(metas)}
    tile_meta: list = [None] * len(metas)
    with CogWriter(output, frame, block_cells=chunk_cells, cog_block_cells=cog_block_cells) as cog:
        _write_empty_chunks(cog, layout, set(last_tile))
        for future in as_completed(metas + chunk_futures):
            result = future.result()
            if isinstance(result, ChunkHeights):
                row0, _, col0, _ = layout.window(result.chunk)
                cog.write(row0, col0, result.z_m)
                counts[0] += result.cells_with_points
                counts[1] += result.cells_with_data
            else:
                tile_meta[meta_of[future.key]] = result
                if progress is not None:
                    progress(result[0])
            future.release()  # a chunk's heights leave the cluster once written
        _check_plan(survey.paths, planned, tile_meta)
    read = sum(meta[0] for meta in tile_meta)
    outside = sum(meta[1] for meta in tile_meta)
    return frame, GridSummary(options.stat, read, outside, counts[0], counts[1], reprojection.note)


def _first_height(client, paths: Sequence[str], job: _Job) -> float | None:
    """The survey's first point inside the frame (the keyed statistics' reference)."""
    for path in paths:
        z_ref = client.submit(_first_height_of, path, job, pure=False).result()
        if z_ref is not None:
            return z_ref
    return None


def _first_height_of(path: str, job: _Job) -> float | None:
    source = open_points(path)
    return first_inside_height(
        source.chunks(min(job.chunk_points, 1 << 16)), job.layout.frame, points_crs=job.points_crs
    )


def _bin_tile(path: str, job: _Job) -> TilePartials:
    source = open_points(path)
    return tile_partials(
        source.chunks(job.chunk_points),
        job.layout,
        job.options,
        z_ref_m=job.z_ref_m,
        points_crs=job.points_crs,
    )


def _meta(tile: TilePartials) -> tuple[int, int, frozenset[int]]:
    return tile.points_read, tile.points_outside, frozenset(tile.parts)


def _parts_of(tile: TilePartials, chunk: int) -> list:
    return tile.of_chunk(chunk)


def _heights(chunk: int, job: _Job, *parts: list) -> ChunkHeights:
    return chunk_values(chunk, parts, job.layout, job.options, z_ref_m=job.z_ref_m)


def _write_empty_chunks(cog: CogWriter, layout: MapChunks, touched: set[int]) -> None:
    import numpy as np

    for chunk in range(layout.chunk_count):
        if chunk not in touched:
            row0, row1, col0, col1 = layout.window(chunk)
            cog.write(row0, col0, np.full((row1 - row0, col1 - col0), np.nan, np.float32))


def _check_plan(paths: Sequence[str], planned: list[list[int]], metas: list) -> None:
    """Every tile's points fell in the chunks its header's bounds promised."""
    for path, chunks, (_, _, touched) in zip(paths, planned, metas, strict=True):
        if not touched <= set(chunks):
            raise CorruptFileError(
                f"{path} holds points outside the bounds its header declares; "
                "grid it without --dask or fix its header"
            )
