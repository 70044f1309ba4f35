"""Gridding a tiled survey tile by tile and map chunk by map chunk, with PointGridder's bits.

A survey of many point tiles grids in two steps that can run anywhere (terrain.io's Dask
adapter runs them on a cluster): ``tile_partials`` bins one tile's points into square map
chunks (``MapChunks``, 512 x 512 cells by default), ``chunk_values`` combines the partials of
every tile touching one chunk into that chunk's heights. The result equals
``PointGridder`` fed the tiles in order, in the same chunks of points, bit for bit:

* "mean": PointGridder adds, per block of points, np.bincount's sums (each a sequential sum
  in point order) into the cell's running sum. A tile keeps each block's sums per cell
  (sparse), and the chunk adds them in the same order, tile by tile, block by block: the same
  float64 additions in the same order.
* "min", "max": exact in any order; counts are integers.
* "lowest-cluster", "median": the statistic of a cell depends only on its sorted float32
  heights relative to the first point of the survey (z_ref, ``first_inside_height``); a tile
  keeps per chunk its (cell, height) keys and the chunk sorts them all together.

Memory: a tile holds its own partials only (8 bytes a point for the keyed statistics, about
16 bytes a touched cell per block for "mean"); a chunk holds the partials of its cells.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from embank.terrain.clusters import (
    cell_height_keys,
    lowest_cluster_mean,
    median_per_cell,
    split_keys,
)
from embank.terrain.errors import GriddingError
from embank.terrain.frame import MapFrame
from embank.terrain.gridding import (
    _BLOCK_POINTS,
    DEFAULT_CLUSTER_TOLERANCE_M,
    DEFAULT_MIN_POINTS,
    DEFAULT_STAT,
    _cell_index,
    _check_options,
    _checked_points,
)
from embank.terrain.reproject import Reprojection

DEFAULT_CHUNK_CELLS = 512
_KEYED = ("lowest-cluster", "median")


@dataclass(frozen=True)
class GridOptions:
    """The statistic and its parameters, as PointGridder takes them."""

    stat: str = DEFAULT_STAT
    min_points: int = DEFAULT_MIN_POINTS
    cluster_tolerance_m: float = DEFAULT_CLUSTER_TOLERANCE_M

    def __post_init__(self) -> None:
        _check_options(self.stat, self.min_points, self.cluster_tolerance_m)

    @property
    def keyed(self) -> bool:
        """True when the statistic needs every height of a cell (sorted keys)."""
        return self.stat in _KEYED


@dataclass(frozen=True)
class MapChunks:
    """A frame cut into square chunks of chunk_cells x chunk_cells cells (a power of two),
    numbered row-major
    from the south-west chunk; the last row and column of chunks may be smaller."""

    frame: MapFrame
    chunk_cells: int = DEFAULT_CHUNK_CELLS

    def __post_init__(self) -> None:
        size = self.chunk_cells
        if isinstance(size, bool) or int(size) != size or size < 16 or size & (size - 1):
            raise GriddingError(f"chunk_cells must be a power of two >= 16, got {size!r}")
        if self.chunk_count * size * size > 1 << 32:
            raise GriddingError(f"{self.frame.shape} cells in chunks of {size} need > 2^32 keys")

    @property
    def chunk_rows(self) -> int:
        return -(-self.frame.rows // self.chunk_cells)

    @property
    def chunk_cols(self) -> int:
        return -(-self.frame.cols // self.chunk_cells)

    @property
    def chunk_count(self) -> int:
        return self.chunk_rows * self.chunk_cols

    @property
    def cells_per_chunk(self) -> int:
        """Cells of a full chunk: every chunk is binned on this many (edge chunks cropped)."""
        return self.chunk_cells * self.chunk_cells

    def window(self, chunk: int) -> tuple[int, int, int, int]:
        """(row0, row1, col0, col1) of the chunk's cells in the frame, ends exclusive."""
        if not 0 <= chunk < self.chunk_count:
            raise GriddingError(f"chunk must be in [0, {self.chunk_count}), got {chunk}")
        size = self.chunk_cells
        row0, col0 = (chunk // self.chunk_cols) * size, (chunk % self.chunk_cols) * size
        return row0, min(row0 + size, self.frame.rows), col0, min(col0 + size, self.frame.cols)

    def chunks_of_box(self, bounds: tuple[float, float, float, float]) -> list[int]:
        """Chunks a box (min_x, min_y, max_x, max_y, frame CRS) touches, one cell of margin
        around it so that points on its edges are never missed; [] when it misses the frame."""
        frame, res = self.frame, self.frame.resolution_m
        min_x, min_y, max_x, max_y = bounds
        if max_x < frame.origin_x_m or min_x > frame.max_x_m:
            return []
        if max_y < frame.origin_y_m or min_y > frame.max_y_m:
            return []
        col0 = max(int(np.floor((min_x - frame.origin_x_m) / res)) - 1, 0)
        col1 = min(int(np.floor((max_x - frame.origin_x_m) / res)) + 1, frame.cols - 1)
        row0 = max(int(np.floor((min_y - frame.origin_y_m) / res)) - 1, 0)
        row1 = min(int(np.floor((max_y - frame.origin_y_m) / res)) + 1, frame.rows - 1)
        size = self.chunk_cells
        return [
            r * self.chunk_cols + c
            for r in range(row0 // size, row1 // size + 1)
            for c in range(col0 // size, col1 // size + 1)
        ]

    def split(self, cell: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Chunk and cell within the chunk (row-major, chunk_cells wide) of flat frame cells."""
        shift, mask = self.chunk_cells.bit_length() - 1, self.chunk_cells - 1
        row, col = np.divmod(cell, self.frame.cols)
        chunk = row >> shift
        chunk *= self.chunk_cols
        chunk += col >> shift
        row &= mask
        row <<= shift
        col &= mask
        row |= col
        return chunk, row


@dataclass(frozen=True, eq=False)
class TilePartials:
    """One tile's partial aggregates per chunk (see the module docstring for their form)."""

    points_read: int
    points_outside: int
    parts: dict[int, list[tuple[np.ndarray, ...]]] = field(repr=False)

    def of_chunk(self, chunk: int) -> list[tuple[np.ndarray, ...]]:
        """The partials of one chunk, in the tile's point order ([] when it has none)."""
        return self.parts.get(chunk, [])


@dataclass(frozen=True, eq=False)
class ChunkHeights:
    """A chunk's heights (float32, rows south to north, shape of its window) and counts."""

    chunk: int
    z_m: np.ndarray
    cells_with_points: int
    cells_with_data: int


def first_inside_height(
    chunks: Iterable[np.ndarray], frame: MapFrame, *, points_crs: str | None = None
) -> float | None:
    """Height of the first point inside the frame (PointGridder's reference for float32
    heights), None when no point of the chunks is inside."""
    reprojection = Reprojection(points_crs, frame.crs)
    for chunk in chunks:
        points = _checked_points(chunk)
        for start in range(0, points.shape[0], _BLOCK_POINTS):
            block = points[start : start + _BLOCK_POINTS]
            x, y = reprojection.xy(block[:, 0], block[:, 1])
            cell, inside = _cell_index(frame, x, y)
            if cell.size:
                z = block[:, 2] if inside is None else block[:, 2][inside]
                return float(z[0])
    return None


def tile_partials(
    chunks: Iterable[np.ndarray],
    layout: MapChunks,
    options: GridOptions,
    *,
    z_ref_m: float | None = None,
    points_crs: str | None = None,
) -> TilePartials:
    """Bin one tile's points, given as the (N, 3) chunks PointGridder.add would get, into
    per-chunk partials. z_ref_m (the survey's first_inside_height) is needed by the keyed
    statistics."""
    if options.keyed and z_ref_m is None:
        raise GriddingError(f"stat {options.stat!r} needs z_ref_m, the survey's first height")
    binner = _TileBinner(layout, options, z_ref_m, Reprojection(points_crs, layout.frame.crs))
    for chunk in chunks:
        points = _checked_points(chunk)
        binner.points_read += points.shape[0]
        for start in range(0, points.shape[0], _BLOCK_POINTS):  # PointGridder's blocks
            binner.add_block(points[start : start + _BLOCK_POINTS])
    return binner.partials()


class _TileBinner:
    def __init__(self, layout: MapChunks, options: GridOptions, z_ref_m, reprojection) -> None:
        self.layout, self.options = layout, options
        self.z_ref_m, self.reprojection = z_ref_m, reprojection
        self.points_read = 0
        self.points_outside = 0
        self.parts: dict[int, list[tuple[np.ndarray, ...]]] = {}
        self.extremes: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # min/max: count, value

    def add_block(self, block: np.ndarray) -> None:
        x, y = self.reprojection.xy(block[:, 0], block[:, 1])
        cell, inside = _cell_index(self.layout.frame, x, y)
        z = block[:, 2]
        if inside is not None:
            z = z[inside]
            self.points_outside += int(inside.size - cell.size)
        if not cell.size:
            return
        if self.options.keyed:
            z = (z - self.z_ref_m).astype(np.float32)  # as PointGridder, on the whole block
        chunk, local = self.layout.split(cell)
        counts = np.bincount(chunk, minlength=self.layout.chunk_count)
        ids = np.flatnonzero(counts)
        if ids.size == 1:  # the block lies in one chunk
            self._add(int(ids[0]), local, z)
            return
        # a stable sort keeps the point order within each chunk (mean's sums depend on it)
        small = chunk.astype(np.uint16) if self.layout.chunk_count <= 1 << 16 else chunk
        order = np.argsort(small, kind="stable")
        local, z = local[order], z[order]
        stops = np.cumsum(counts[ids])
        for chunk_id, start, stop in zip(ids.tolist(), stops - counts[ids], stops, strict=True):
            self._add(chunk_id, local[start:stop], z[start:stop])

    def _add(self, chunk: int, local: np.ndarray, z: np.ndarray) -> None:
        n = self.layout.cells_per_chunk
        stat = self.options.stat
        if self.options.keyed:
            keys = cell_height_keys(local, z, n_cells=n)
            self.parts.setdefault(chunk, []).append((keys,))
        elif stat == "mean":
            count = np.bincount(local, minlength=n)
            sums = np.bincount(local, weights=z, minlength=n)  # sequential, in point order
            touched = np.flatnonzero(count).astype(np.uint32)
            self.parts.setdefault(chunk, []).append((touched, sums[touched], count[touched]))
        else:
            if chunk not in self.extremes:
                fill = np.inf if stat == "min" else -np.inf
                self.extremes[chunk] = (np.zeros(n, np.int64), np.full(n, fill))
            count, extreme = self.extremes[chunk]
            count += np.bincount(local, minlength=n)
            (np.minimum if stat == "min" else np.maximum).at(extreme, local, z)

    def partials(self) -> TilePartials:
        parts = self.parts
        if self.options.keyed:  # one key array per chunk (the chunk sorts them all, once)
            parts = {c: [(np.concatenate([p[0] for p in ps]),)] for c, ps in parts.items()}
        for chunk, (count, extreme) in self.extremes.items():
            touched = np.flatnonzero(count).astype(np.uint32)
            parts[chunk] = [(touched, extreme[touched], count[touched])]
        return TilePartials(self.points_read, self.points_outside, parts)


def chunk_values(
    chunk: int,
    tile_parts: Iterable[list[tuple[np.ndarray, ...]]],
    layout: MapChunks,
    options: GridOptions,
    *,
    z_ref_m: float | None = None,
) -> ChunkHeights:
    """A chunk's heights from its partials (``TilePartials.of_chunk``) of every tile that
    touches it, given in the survey's tile order."""
    n = layout.cells_per_chunk
    count = np.zeros(n, np.int64)
    stat = options.stat
    if options.keyed:
        runs = [p[0] for parts in tile_parts for p in parts]
        keys = np.concatenate(runs) if runs else np.zeros(0, np.uint64)
        keys.sort()  # integer values: the order of the tiles' keys does not matter
        cell, z = split_keys(keys)
        if cell.size:
            count = np.bincount(cell, minlength=n)
        if stat == "median":
            values = median_per_cell(cell, z, n_cells=n, min_points=options.min_points)
        else:
            values = lowest_cluster_mean(
                cell,
                z,
                n_cells=n,
                min_points=options.min_points,
                tolerance_m=options.cluster_tolerance_m,
            )
        if z_ref_m is not None:
            values += z_ref_m
    else:
        acc = np.zeros(n) if stat == "mean" else np.full(n, np.inf if stat == "min" else -np.inf)
        for parts in tile_parts:
            for touched, value, part_count in parts:
                count[touched] += part_count
                if stat == "mean":
                    acc[touched] += value  # the same additions, in the same order
                else:
                    pick = np.minimum if stat == "min" else np.maximum
                    acc[touched] = pick(acc[touched], value)
        enough = count >= options.min_points
        with np.errstate(invalid="ignore", divide="ignore"):
            values = np.where(enough, acc / count if stat == "mean" else acc, np.nan)
    row0, row1, col0, col1 = layout.window(chunk)
    size = layout.chunk_cells
    z_m = values.astype(np.float32).reshape(size, size)[: row1 - row0, : col1 - col0]
    return ChunkHeights(
        chunk,
        np.ascontiguousarray(z_m),
        int(np.count_nonzero(count)),
        int(np.count_nonzero(~np.isnan(z_m))),
    )
