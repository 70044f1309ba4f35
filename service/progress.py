"""Progress of a build: share of the design's volume moved and the error against the desired map."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from terrain.elevation_map import ElevationMap
from terrain.metrics import normal_error_m


@dataclass(frozen=True)
class Progress:
    moved_share: float | None
    mean_error_m: float | None
    error_cells: int


def progress_of(original: ElevationMap, current: ElevationMap, desired: ElevationMap) -> Progress:
    """Progress of current between original and desired (all on one grid).

    moved_share = 1 - sum|desired - current| / sum|desired - original| over cells known in
    all three, clipped to [0, 1] (1 when nothing is to move); mean_error_m is the mean
    absolute error of current along the desired surface's normal (paper Sect. 4).
    """
    error = np.abs(normal_error_m(current, desired))
    known = np.isfinite(error)
    error_cells = int(np.count_nonzero(known))
    mean_error = float(np.sum(error, where=known) / error_cells) if error_cells else None
    # float32 differences; NaN wherever one of the three heights is unknown.
    to_move = np.abs(desired.z_m - original.z_m)
    left = np.abs(desired.z_m - current.z_m)
    all_known = np.isfinite(to_move) & np.isfinite(left)
    if not all_known.any():
        moved = None
    else:
        total = float(np.sum(to_move, where=all_known, dtype=np.float64))
        remaining = float(np.sum(left, where=all_known, dtype=np.float64))
        moved = 1.0 if total <= 1e-9 else min(1.0, max(0.0, 1.0 - remaining / total))
    if mean_error is not None and not math.isfinite(mean_error):
        mean_error = None
    return Progress(moved, mean_error, error_cells)


def error_map_m(current: ElevationMap, desired: ElevationMap) -> np.ndarray:
    """Signed normal error of current against desired, float32 of the grid's shape, NaN unknown."""
    return normal_error_m(current, desired).astype(np.float32)
