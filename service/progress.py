"""Progress of a build: share of the design's volume moved and the error against the desired map.

moved_share = (volume moved toward the design) / (volume the design needs), over the design's
footprint (cells whose part label is not Part.OUTSIDE, design/parts.py). Per footprint cell
with need = desired - original and change = current - original (heights in m):

    counted    |need| >= noise floor        (nothing measurable to move otherwise)
    moved      clip(sign(need) * change, 0, |need|),  change := 0 where |change| < floor
    share      sum(moved) / sum(|need|)     over counted cells known in all three maps

Cut and fill both count (bank volume, the swell factor does not enter). Soil moved the wrong
way counts 0, beyond the target at most the need (the error shows the overshoot). Changes
outside the footprint (noise of the excavator's map, spoil heaps) do not count.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from design.parts import Part
from terrain.elevation_map import ElevationMap
from terrain.metrics import normal_error_m

# Per-cell height changes below this count as survey noise, not digging: the excavator's map
# moves by a few cm on every cell between surveys, while a bucket load changes its cells by
# decimetres. 0.05 m is about the paper's mean build error per cell (0.056 m, Sect. 4).
MOVED_NOISE_FLOOR_M = 0.05


@dataclass(frozen=True)
class Progress:
    moved_share: float | None
    mean_error_m: float | None
    error_cells: int


def progress_of(
    original: ElevationMap,
    current: ElevationMap,
    desired: ElevationMap,
    part: np.ndarray,
    *,
    noise_floor_m: float = MOVED_NOISE_FLOOR_M,
) -> Progress:
    """Progress of current between original and desired (all on one grid).

    Parameters
    ----------
    original, current, desired : ElevationMap
        The design's first survey, the latest survey and the revision's desired map.
    part : ndarray of shape (rows, cols)
        The revision's part labels (design.parts.Part); the footprint is ``part != OUTSIDE``.
    noise_floor_m : float
        Per-cell height changes (and needs) below this count as none.

    Returns
    -------
    Progress
        moved_share as in the module docstring (1.0 when the footprint needs nothing, None
        when no footprint cell is known in all three maps); mean_error_m is the mean absolute
        error of current along the desired surface's normal over every known cell (paper
        Sect. 4).
    """
    part = np.asarray(part)
    if part.shape != desired.frame.shape:
        raise ValueError(f"part must have the grid's shape {desired.frame.shape}, got {part.shape}")
    if not (noise_floor_m >= 0 and math.isfinite(noise_floor_m)):
        raise ValueError(f"noise_floor_m must be a finite number >= 0, got {noise_floor_m}")
    error = np.abs(normal_error_m(current, desired))
    known = np.isfinite(error)
    error_cells = int(np.count_nonzero(known))
    mean_error = float(np.sum(error, where=known) / error_cells) if error_cells else None
    if mean_error is not None and not math.isfinite(mean_error):
        mean_error = None
    moved = moved_share_of(
        original.z_m, current.z_m, desired.z_m, part != Part.OUTSIDE, noise_floor_m=noise_floor_m
    )
    return Progress(moved, mean_error, error_cells)


def moved_share_of(
    original_m: np.ndarray,
    current_m: np.ndarray,
    desired_m: np.ndarray,
    footprint: np.ndarray,
    *,
    noise_floor_m: float,
) -> float | None:
    """Volume moved toward desired / volume desired needs, over the footprint cells (module docstring).

    Parameters
    ----------
    original_m, current_m, desired_m : ndarray of shape (rows, cols)
        Heights [m], NaN unknown.
    footprint : ndarray of bool, shape (rows, cols)
        Cells of the design.
    """
    o = original_m[footprint].astype(np.float64)
    c = current_m[footprint].astype(np.float64)
    d = desired_m[footprint].astype(np.float64)
    known = np.isfinite(o) & np.isfinite(c) & np.isfinite(d)
    if not known.any():
        return None
    need = (d - o)[known]
    change = (c - o)[known]
    counted = np.abs(need) >= noise_floor_m
    need, change = need[counted], change[counted]
    total = float(np.abs(need).sum())
    if total <= 1e-9:
        return 1.0
    change = np.where(np.abs(change) >= noise_floor_m, change, 0.0)
    toward = np.clip(np.sign(need) * change, 0.0, np.abs(need))
    return min(1.0, float(toward.sum()) / total)


def error_map_m(current: ElevationMap, desired: ElevationMap) -> np.ndarray:
    """Signed normal error of current against desired, float32 of the grid's shape, NaN unknown."""
    return normal_error_m(current, desired).astype(np.float32)
