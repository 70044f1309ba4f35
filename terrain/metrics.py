"""Error metrics between an actual and a desired surface, measured as the paper does.

The error of a cell is its distance to the desired surface along that surface's normal
(paper Sect. 4: "in the normal direction of the desired surface"), not the vertical gap:
``e_n = dz / sqrt(1 + zx^2 + zy^2)`` with ``dz = actual - desired`` and ``zx, zy`` the
desired surface's gradients by central differences. A 3 cm vertical error on a 35 deg
face is 3 cm x cos(35 deg) = 2.46 cm. Positive errors are excess soil, negative missing soil.
"""

from __future__ import annotations

import numpy as np

from embank.terrain.elevation_map import ElevationMap
from embank.terrain.errors import MetricError


def _arrays(actual, desired, resolution_m):
    if isinstance(actual, ElevationMap) and isinstance(desired, ElevationMap):
        if not actual.frame.same_grid(desired.frame):
            raise MetricError("actual and desired must lie on the same grid")
        return (
            actual.z_m.astype(np.float64),
            desired.z_m.astype(np.float64),
            actual.frame.resolution_m,
        )
    a = np.asarray(getattr(actual, "z_m", actual), dtype=np.float64)
    d = np.asarray(getattr(desired, "z_m", desired), dtype=np.float64)
    if a.shape != d.shape or a.ndim != 2:
        raise MetricError(f"actual {a.shape} and desired {d.shape} must be 2-D arrays of one shape")
    if resolution_m is None:
        frame = getattr(actual, "frame", None) or getattr(desired, "frame", None)
        if frame is None:
            raise MetricError("resolution_m is needed when plain arrays are given")
        resolution_m = frame.resolution_m
    if not (np.isfinite(resolution_m) and resolution_m > 0):
        raise MetricError(f"resolution_m must be a finite number > 0, got {resolution_m!r}")
    return a, d, float(resolution_m)


def normal_error_m(actual, desired, *, resolution_m: float | None = None) -> np.ndarray:
    """Signed error along the desired surface's normal, per cell.

    Parameters
    ----------
    actual, desired : ElevationMap, or ndarray of shape (rows, cols) with ``resolution_m``.
    resolution_m : cell size in [m], needed only for plain arrays.

    Returns
    -------
    ndarray of shape (rows, cols), float64, in [m]; NaN where either height is unknown.
    """
    a, d, res = _arrays(actual, desired, resolution_m)
    if min(d.shape) >= 2:
        zy, zx = np.gradient(d, res)
    else:
        zy = zx = np.zeros_like(d)
    # Where a neighbour of the desired surface is unknown the gradient is NaN: treat as flat.
    zx = np.nan_to_num(zx, nan=0.0)
    zy = np.nan_to_num(zy, nan=0.0)
    return (a - d) / np.sqrt(1.0 + zx * zx + zy * zy)


def _masked_abs(errors: np.ndarray, mask) -> np.ndarray:
    if mask is None:
        mask = np.ones(errors.shape, dtype=bool)
    mask = np.asarray(mask, dtype=bool)
    if mask.shape != errors.shape:
        raise MetricError(f"mask has shape {mask.shape}, the maps have {errors.shape}")
    values = np.abs(errors[mask])
    return values[np.isfinite(values)]


def mean_abs_error_m(actual, desired, *, mask=None, resolution_m: float | None = None) -> float:
    """Mean absolute normal error over the cells of ``mask`` (all cells if None); NaN if none."""
    return mean_abs_m(normal_error_m(actual, desired, resolution_m=resolution_m), mask)


def p95_abs_error_m(actual, desired, *, mask=None, resolution_m: float | None = None) -> float:
    """95th percentile of the absolute normal error over ``mask``; NaN if no cell."""
    return p95_abs_m(normal_error_m(actual, desired, resolution_m=resolution_m), mask)


def mean_abs_m(errors_m: np.ndarray, mask=None) -> float:
    """Mean of |errors_m| (e.g. normal_error_m's) over the finite cells of ``mask``; NaN if none."""
    values = _masked_abs(errors_m, mask)
    return float(values.mean()) if values.size else float("nan")


def p95_abs_m(errors_m: np.ndarray, mask=None) -> float:
    """95th percentile of |errors_m| over the finite cells of ``mask``; NaN if none."""
    values = _masked_abs(errors_m, mask)
    return float(np.percentile(values, 95.0)) if values.size else float("nan")
