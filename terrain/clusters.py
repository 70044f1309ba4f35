"""Per-cell height statistics that need every point: lowest-cluster mean and median.

grid_map_pcl (ANYbotics/grid_map, see FACTS.md) bins points per cell, clusters each cell's
points (Euclidean, tolerance 0.05 m) and takes the mean height of the lowest cluster, so
vegetation, people and the machine's arm above the ground drop out. Within one cell of a
few centimetres the clusters are separated by height, so we cluster along z only: sorted
heights of one cell split wherever two neighbours are more than the tolerance apart.

Everything is vectorised over all points at once: one sort by (cell, height), then run
boundaries, sizes by np.diff and sums by np.add.reduceat; no Python loop over cells.
"""

from __future__ import annotations

import numpy as np

# A float64 key cell + height fraction keeps 52 - log2(cells) bits for the height; below
# this resolution of the height we sort with lexsort instead (exact, about 3x slower).
_KEY_HEIGHT_RESOLUTION_M = 1e-6


def sort_by_cell_then_height(cell: np.ndarray, z_m: np.ndarray, *, n_cells: int):
    """Points ordered by cell, then by height.

    Parameters
    ----------
    cell : ndarray of shape (N,), int; flat cell index in [0, n_cells).
    z_m : ndarray of shape (N,), float; heights.
    n_cells : number of cells of the grid.

    Returns
    -------
    cell_sorted : ndarray (N,) int64, z_sorted : ndarray (N,) float64.
    """
    if cell.size == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.float64)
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
    breaks = np.diff(cell_sorted) != 0
    breaks |= np.diff(z_sorted) > tolerance_m
    starts = np.flatnonzero(np.concatenate(([True], breaks)))
    sizes = np.diff(np.append(starts, cell_sorted.size))
    sums = np.add.reduceat(z_sorted, starts)
    big = sizes >= min_points
    big_cells = cell_sorted[starts[big]]
    # clusters come in ascending height within a cell: the first big one is the lowest
    first = np.ones(big_cells.size, dtype=bool)
    first[1:] = big_cells[1:] != big_cells[:-1]
    out[big_cells[first]] = sums[big][first] / sizes[big][first]
    return out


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
    out[cell_sorted[starts[ok]]] = 0.5 * (z_sorted[lo] + z_sorted[hi])
    return out
