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

The error is the paper's (Sect. 4): |current - desired| along the desired surface's normal
(terrain.metrics), over the cells the excavator works, WORKED_PARTS (swale and front face;
a mesh plan labels every footprint cell FRONT_FACE, design/mesh_plan.py, so there it is the
whole footprint), as the fabrication simulator's reports measure it. Cells off the design
do not dilute it. mean_error_by_part_m gives the same mean per part present.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from embank.terrain.elevation_map import ElevationMap
from embank.terrain.metrics import mean_abs_m, normal_error_m, p95_abs_m
from embank.terrain.parts import Part

# Per-cell height changes below this count as survey noise, not digging: the excavator's map
# moves by a few cm on every cell between surveys, while a bucket load changes its cells by
# decimetres. 0.05 m is about the paper's mean build error per cell (0.056 m, Sect. 4).
MOVED_NOISE_FLOOR_M = 0.05

# The parts the excavator works (design/parts.py; paper Sect. 3): the error is measured there.
WORKED_PARTS = (Part.SWALE, Part.FRONT_FACE)


@dataclass(frozen=True)
class Progress:
    moved_share: float | None
    mean_error_m: float | None
    error_cells: int
    mean_error_by_part_m: dict[str, float] = field(default_factory=dict)
    p95_abs_error_m: float | None = None


@dataclass(frozen=True)
class BuildError:
    """The paper's error (Sect. 4) of a survey against a desired map over the worked parts."""

    mean_error_m: float | None
    p95_abs_error_m: float | None
    error_cells: int
    mean_error_by_part_m: dict[str, float]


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
        The revision's part labels (terrain.parts.Part); the footprint is ``part != OUTSIDE``.
    noise_floor_m : float
        Per-cell height changes (and needs) below this count as none.

    Returns
    -------
    Progress
        moved_share as in the module docstring (1.0 when the footprint needs nothing, None
        when no footprint cell is known in all three maps); the error fields as in
        build_error_of.
    """
    part = np.asarray(part)
    if part.shape != desired.frame.shape:
        raise ValueError(f"part must have the grid's shape {desired.frame.shape}, got {part.shape}")
    if not (noise_floor_m >= 0 and math.isfinite(noise_floor_m)):
        raise ValueError(f"noise_floor_m must be a finite number >= 0, got {noise_floor_m}")
    error = build_error_of(current, desired, part)
    moved = moved_share_of(
        original.z_m, current.z_m, desired.z_m, part != Part.OUTSIDE, noise_floor_m=noise_floor_m
    )
    return Progress(
        moved,
        error.mean_error_m,
        error.error_cells,
        error.mean_error_by_part_m,
        error.p95_abs_error_m,
    )


def build_error_of(current: ElevationMap, desired: ElevationMap, part: np.ndarray) -> BuildError:
    """Mean and 95th percentile |normal error| over the worked parts, and the mean per part.

    Parameters
    ----------
    current, desired : ElevationMap
        The survey and the desired map, on one grid.
    part : ndarray of shape (rows, cols)
        Part labels (terrain.parts.Part).

    Returns
    -------
    BuildError
        mean_error_m and p95_abs_error_m over the WORKED_PARTS cells known in both maps (None
        when there is none), error_cells their count, mean_error_by_part_m the mean per part
        name ('swale', 'front_face', 'crest', 'back_face') for each part with a known cell.
    """
    if not current.frame.same_grid(desired.frame):
        raise ValueError("current and desired must lie on the same grid")
    part = np.asarray(part)
    if part.shape != desired.frame.shape:
        raise ValueError(f"part must have the grid's shape {desired.frame.shape}, got {part.shape}")
    window = _window(part != Part.OUTSIDE)
    if window is None:
        return BuildError(None, None, 0, {})
    a, d, p = current.z_m[window], desired.z_m[window], part[window]
    errors = normal_error_m(a, d, resolution_m=desired.frame.resolution_m)  # once, masked below
    worked = np.isin(p, WORKED_PARTS)
    by_part = {}
    for label in Part:
        cells = p == label
        if label is not Part.OUTSIDE and cells.any():
            value = _finite(mean_abs_m(errors, cells))
            if value is not None:
                by_part[label.key] = value
    return BuildError(
        _finite(mean_abs_m(errors, worked)),
        _finite(p95_abs_m(errors, worked)),
        int(np.count_nonzero(worked & np.isfinite(a) & np.isfinite(d))),
        by_part,
    )


def _window(footprint: np.ndarray) -> tuple[slice, slice] | None:
    """The footprint's bounding box grown by one cell (clipped to the grid), None if empty.

    The normal error of a footprint cell needs only its direct neighbours (central
    differences), so the metrics on this window equal those on the whole grid: a window edge
    is either the grid's edge or a cell off the footprint. It keeps a small design on a large
    site cheap.
    """
    rows = np.flatnonzero(footprint.any(axis=1))
    if rows.size == 0:
        return None
    cols = np.flatnonzero(footprint.any(axis=0))
    n_rows, n_cols = footprint.shape
    return (
        slice(max(int(rows[0]) - 1, 0), min(int(rows[-1]) + 2, n_rows)),
        slice(max(int(cols[0]) - 1, 0), min(int(cols[-1]) + 2, n_cols)),
    )


def _finite(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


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
