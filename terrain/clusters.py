"""Per-cell height statistics that need every point: lowest-cluster mean and median.

grid_map_pcl (ANYbotics/grid_map, see FACTS.md) bins points per cell, clusters each cell's
points (Euclidean, tolerance 0.05 m) and takes the mean height of the lowest cluster, so
vegetation, people and the machine's arm above the ground drop out. Within one cell of a
few centimetres the clusters are separated by height, so we cluster along z only: sorted
heights of one cell split wherever two neighbours are more than the tolerance apart.

Everything is vectorised over all points at once: one sort by (cell, height), then run
boundaries, sizes by np.diff and sums by np.add.reduceat; no Python loop over cells.

The sort: float32 heights (what the gridder keeps) and the cell index pack losslessly into
one uint64 key, the cell in the high 32 bits and the height's IEEE-754 bits, mapped to an
unsigned order, in the low 32 bits (for a float32 f >= 0 the bits order like f; negative f
order reversed, so the mapping sets the sign bit of f >= 0 and inverts f < 0). Sorting these
integer values (np.sort, no argsort + gather) orders by cell then height exactly, and the
sorted halves are the cells and heights again, bit for bit. Float64 heights use a float64
key cell + height fraction instead (or an exact lexsort when that key is too coarse).
"""

from __future__ import annotations

import sys

import numpy as np

from embank.terrain.errors import GriddingError

# A float64 key cell + height fraction keeps 52 - log2(cells) bits for the height; below
# this resolution of the height we sort with lexsort instead (exact, but slower).
_KEY_HEIGHT_RESOLUTION_M = 1e-6
# the most cells a uint64 key holds beside the 32 bits of a float32 height
MAX_KEY_CELLS = 1 << 32
_SIGN_BIT = np.uint32(0x80000000)
# which uint32 half of a uint64 holds its high bits, in memory order
_HIGH_HALF = 1 if sys.byteorder == "little" else 0
# points per block of the gap test: float64 temporaries stay small and in cache
_BLOCK_POINTS = 1 << 20


def cell_height_keys(
    cell: np.ndarray, z_m: np.ndarray, *, n_cells: int, out: np.ndarray | None = None
) -> np.ndarray:
    """Order-preserving, lossless uint64 keys of (cell, float32 height).

    Parameters
    ----------
    cell : ndarray of shape (N,), int; flat cell index in [0, n_cells).
    z_m : ndarray of shape (N,), float32; heights, finite.
    n_cells : number of cells of the grid, at most MAX_KEY_CELLS.
    out : optional uint64 ndarray of shape (N,) to write the keys into.

    Returns
    -------
    ndarray of shape (N,), uint64; key order is (cell, height) order, and split_keys
    returns cell and height exactly.
    """
    if n_cells > MAX_KEY_CELLS:
        raise GriddingError(
            f"n_cells must be at most {MAX_KEY_CELLS} for uint64 keys, got {n_cells}"
        )
    z32 = np.asarray(z_m)
    if z32.dtype != np.float32:
        raise GriddingError(f"z_m must be float32 for lossless keys, got dtype {z32.dtype}")
    # all ones for f < 0 (arithmetic shift of the sign), the sign bit alone for f >= 0
    low = (z32.view(np.int32) >> 31).view(np.uint32)
    low |= _SIGN_BIT
    low ^= z32.view(np.uint32)
    key = np.empty(z32.shape, np.uint64) if out is None else out
    np.copyto(key, cell, casting="unsafe")  # cell >= 0
    key <<= np.uint64(32)
    key |= low
    return key


def split_keys(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cells and float32 heights of uint64 keys from cell_height_keys (exact inverse).

    Parameters
    ----------
    keys : ndarray of shape (N,), uint64, C-contiguous.

    Returns
    -------
    cell : ndarray (N,) uint32, a strided view into keys (no copy);
    z_m : ndarray (N,) float32.
    """
    halves = np.ascontiguousarray(keys, dtype=np.uint64).view(np.uint32).reshape(-1, 2)
    low = halves[:, 1 - _HIGH_HALF]
    # sign bit set: f >= 0, clear it; sign bit clear: f < 0, invert all bits
    mask = low >> np.uint32(31)
    mask -= np.uint32(1)
    mask |= _SIGN_BIT
    mask ^= low
    return halves[:, _HIGH_HALF], mask.view(np.float32)


def sort_by_cell_then_height(cell: np.ndarray, z_m: np.ndarray, *, n_cells: int):
    """Points ordered by cell, then by height.

    Parameters
    ----------
    cell : ndarray of shape (N,), int; flat cell index in [0, n_cells).
    z_m : ndarray of shape (N,), float; heights.
    n_cells : number of cells of the grid.

    Returns
    -------
    cell_sorted : ndarray (N,) of int, z_sorted : ndarray (N,) of float. Float32 heights
    (with n_cells <= MAX_KEY_CELLS) come back exactly, as uint32 cells and float32 heights
    (uint64 keys); other heights as int64 cells and float64 heights.
    """
    if cell.size == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.float64)
    if z_m.dtype == np.float32 and n_cells <= MAX_KEY_CELLS:
        keys = cell_height_keys(cell, z_m, n_cells=n_cells)
        keys.sort()
        return split_keys(keys)
    z_min = float(np.min(z_m))
    span = float(np.max(z_m)) - z_min
    # the fraction stays below 1 by more than the key's rounding, so floor(key) is the cell
    scale = max(span, 1e-12) * (1.0 + 1e-9 + n_cells * 2.0**-50)
    if scale * n_cells * 2.0**-52 > _KEY_HEIGHT_RESOLUTION_M:
        order = np.lexsort((z_m, cell))
        return cell[order].astype(np.int64), z_m[order].astype(np.float64)
    key = np.subtract(z_m, z_min, dtype=np.float64)
    key *= 1.0 / scale
    key += cell
    key.sort()
    cell_sorted = key.astype(np.int64)  # truncation == floor for key >= 0
    key -= cell_sorted  # exact: the fraction that was added
    key *= scale
    key += z_min
    return cell_sorted, key


def lowest_cluster_mean(
    cell_sorted: np.ndarray,
    z_sorted: np.ndarray,
    *,
    n_cells: int,
    min_points: int,
    tolerance_m: float,
) -> np.ndarray:
    """Mean height of each cell's lowest cluster with at least min_points points.

    Parameters
    ----------
    cell_sorted, z_sorted : ndarrays of shape (N,), ordered by cell then height
        (see sort_by_cell_then_height).
    n_cells : number of cells; min_points : smallest accepted cluster;
    tolerance_m : a height gap larger than this between sorted neighbours starts a cluster.

    Returns
    -------
    ndarray of shape (n_cells,), float64; NaN where no cluster is large enough.
    """
    out = np.full(n_cells, np.nan)
    if cell_sorted.size == 0:
        return out
    starts = _run_starts(cell_sorted, z_sorted, tolerance_m)
    sizes = np.diff(starts, append=cell_sorted.size)
    big = sizes >= min_points
    big_starts = starts[big]
    big_cells = cell_sorted[big_starts]
    # clusters come in ascending height within a cell: the first big one is the lowest
    first = np.ones(big_cells.size, dtype=bool)
    np.not_equal(big_cells[1:], big_cells[:-1], out=first[1:])
    sums = np.add.reduceat(z_sorted, starts, dtype=np.float64)  # float64 sums of float32
    out[big_cells[first]] = sums[big][first] / sizes[big][first]
    return out


def _run_starts(cell_sorted: np.ndarray, z_sorted: np.ndarray, tolerance_m: float):
    """Indices where a cluster starts: a new cell, or a float64 height gap > tolerance_m."""
    n = cell_sorted.size
    breaks = np.empty(n, dtype=bool)
    breaks[0] = True
    np.not_equal(cell_sorted[1:], cell_sorted[:-1], out=breaks[1:])
    for start in range(1, n, _BLOCK_POINTS):
        stop = min(start + _BLOCK_POINTS, n)
        gap = np.diff(z_sorted[start - 1 : stop].astype(np.float64))
        breaks[start:stop] |= gap > tolerance_m
    return np.flatnonzero(breaks)


def median_per_cell(
    cell_sorted: np.ndarray, z_sorted: np.ndarray, *, n_cells: int, min_points: int
) -> np.ndarray:
    """Median height of each cell with at least min_points points (NaN elsewhere).

    Parameters
    ----------
    cell_sorted, z_sorted : ndarrays of shape (N,), ordered by cell then height.

    Returns
    -------
    ndarray of shape (n_cells,), float64.
    """
    out = np.full(n_cells, np.nan)
    if cell_sorted.size == 0:
        return out
    starts = np.flatnonzero(np.concatenate(([True], np.diff(cell_sorted) != 0)))
    counts = np.diff(np.append(starts, cell_sorted.size))
    ok = counts >= min_points
    lo = starts[ok] + (counts[ok] - 1) // 2
    hi = starts[ok] + counts[ok] // 2
    out[cell_sorted[starts[ok]]] = 0.5 * (z_sorted[lo].astype(np.float64) + z_sorted[hi])
    return out
