"""Relaxation to the angle of repose: a mass-conserving sand-pile cellular automaton.

Where a cell stands higher above an 8-neighbour than distance x tan(repose), half of the
largest excess leaves it, shared among its downhill neighbours in proportion to their
excess (thermal erosion). Flux leaves one cell and enters another, so sum(z) is conserved
to rounding; no flux crosses the window's edge.
"""

from __future__ import annotations

import math

import numpy as np

from fabrication.soil import SoilParams, window_around
from terrain.frame import MapFrame

_OFFSETS = ((-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1))


def relax_block(
    z_m: np.ndarray, *, resolution_m: float, repose_deg: float, iterations: int, tol_m: float = 1e-4
) -> np.ndarray:
    """Relax a block of heights (float64, no NaN) and return the new block.

    Parameters
    ----------
    z_m : ndarray (rows, cols) of ground heights [m].
    resolution_m : cell size [m]; diagonal neighbours lie sqrt(2) x further.
    repose_deg : angle of repose; steeper slopes between neighbours slide.
    iterations : at most this many passes; stops when no excess is above tol_m.
    """
    z = np.array(z_m, dtype=np.float64)
    rows, cols = z.shape
    tan_r = math.tan(math.radians(repose_deg))
    talus = [tan_r * resolution_m * math.hypot(dr, dc) for dr, dc in _OFFSETS]
    for _ in range(iterations):
        zp = np.pad(z, 1, mode="constant", constant_values=np.inf)
        excess = np.stack(
            [
                np.maximum(z - zp[1 + dr : 1 + dr + rows, 1 + dc : 1 + dc + cols] - t, 0.0)
                for (dr, dc), t in zip(_OFFSETS, talus, strict=True)
            ]
        )
        biggest = excess.max(axis=0)
        if biggest.max() <= tol_m:
            break
        total = excess.sum(axis=0)
        with np.errstate(invalid="ignore", divide="ignore"):
            flux = np.where(total > 0, excess * (0.5 * biggest / total), 0.0)
        z -= flux.sum(axis=0)
        fp = np.pad(flux, ((0, 0), (1, 1), (1, 1)))
        for k, (dr, dc) in enumerate(_OFFSETS):
            z += fp[k, 1 - dr : 1 - dr + rows, 1 - dc : 1 - dc + cols]
    return z


def relax_around(
    z_m: np.ndarray, frame: MapFrame, *, x_m: float, y_m: float, radius_m: float, params: SoilParams
) -> np.ndarray:
    """Relax the square window of half-size radius_m around (x, y); a new full array."""
    win = window_around(frame, x_m, y_m, radius_m)
    out = np.array(z_m, dtype=np.float64)
    out[win] = relax_block(
        out[win],
        resolution_m=frame.resolution_m,
        repose_deg=params.repose_deg,
        iterations=params.relax_iterations,
    )
    return out
