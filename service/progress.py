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
    error = error_map_m(current, desired)
    known = ~np.isnan(error)
    mean_error = float(np.abs(error[known]).mean()) if known.any() else None
    o = original.z_m.astype(np.float64)
    c = current.z_m.astype(np.float64)
    d = desired.z_m.astype(np.float64)
    all_known = ~(np.isnan(o) | np.isnan(c) | np.isnan(d))
    total = float(np.abs(d - o)[all_known].sum())
    if not all_known.any():
        moved = None
    elif total <= 1e-9:
        moved = 1.0
    else:
        remaining = float(np.abs(d - c)[all_known].sum())
        moved = min(1.0, max(0.0, 1.0 - remaining / total))
    if mean_error is not None and not math.isfinite(mean_error):
        mean_error = None
    return Progress(moved, mean_error, int(known.sum()))


def error_map_m(current: ElevationMap, desired: ElevationMap) -> np.ndarray:
    """Signed normal error of current against desired, float32 of the grid's shape, NaN unknown."""
    return normal_error_m(current, desired).astype(np.float32)
