"""BandTerrain: the band cells of a design line on one terrain, split by side.

Everything here depends on the line, the map it lies on and two extent fields of the spec
(``extent.max_offset_m``, ``extent.terrain_smoothing_m``), never on a section parameter:
the station band (design.line.station_band), the reference height z0 of each band cell,
the original terrain of the band cells, and per side of the line (d < 0 swale, d >= 0
embankment) the same values gathered once. A moved section parameter (a slider) reuses
it; design.section builds the section model of the parameters on it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from embank.design.errors import SpecError
from embank.design.line import StationBand, line_length_m
from embank.terrain.elevation_map import ElevationMap


@dataclass(frozen=True, eq=False)
class SideCells:
    """The band cells of one side of the line, in band order.

    index : int64 indices of the cells into the band arrays.
    flat : int64 flat indices of the cells into the frame.
    s_m, d_m, e_m : station, signed offset and overshoot [m] (design.line).
    z0_m : reference terrain height at the cell's station [m], float64.
    terrain_z : original terrain height [m], float64, NaN = unknown.
    """

    index: np.ndarray
    flat: np.ndarray
    s_m: np.ndarray
    d_m: np.ndarray
    e_m: np.ndarray
    z0_m: np.ndarray
    terrain_z: np.ndarray

    @classmethod
    def of(cls, index: np.ndarray, band: StationBand, z0_m, terrain_z) -> SideCells:
        return cls(
            index,
            band.flat[index],
            band.s_m[index],
            band.d_m[index],
            band.e_m[index],
            z0_m[index],
            terrain_z[index],
        )


@dataclass(frozen=True, eq=False)
class BandTerrain:
    """The station band of a line with its terrain: whole (band order) and by side.

    band : the station band (flat indices into the frame, s, d, e).
    t0_m : (n,) original terrain of the band cells, float64, NaN = unknown.
    left, right : the cells with d < 0 (swale side) and d >= 0 (embankment side).
    """

    band: StationBand
    t0_m: np.ndarray
    left: SideCells
    right: SideCells

    @property
    def flat(self) -> np.ndarray:
        return self.band.flat


def band_terrain(
    band: StationBand, original: ElevationMap, line_xy: np.ndarray, *, smoothing_m: float
) -> BandTerrain:
    """The band's cells with z0 (reference_heights along line_xy) and the original terrain."""
    stations, z0_line = reference_heights(original, line_xy, smoothing_m=smoothing_m)
    z0 = np.interp(band.s_m, stations, z0_line)
    t0 = original.z_m.ravel()[band.flat].astype(np.float64)
    on_left = band.d_m < 0
    left, right = np.flatnonzero(on_left), np.flatnonzero(~on_left)
    return BandTerrain(
        band, t0, SideCells.of(left, band, z0, t0), SideCells.of(right, band, z0, t0)
    )


def reference_heights(original: ElevationMap, line_xy: np.ndarray, *, smoothing_m: float):
    """(stations, z0): terrain height along the line every half cell, gaps interpolated, smoothed."""
    res = original.frame.resolution_m
    seg = np.diff(line_xy, axis=0)
    cum = np.r_[0.0, np.cumsum(np.hypot(seg[:, 0], seg[:, 1]))]
    n = max(2, int(np.ceil(line_length_m(line_xy) / (0.5 * res))) + 1)
    stations = np.linspace(0.0, cum[-1], n)
    x = np.interp(stations, cum, line_xy[:, 0])
    y = np.interp(stations, cum, line_xy[:, 1])
    z = original.sample_bilinear(x, y).astype(np.float64)
    known = ~np.isnan(z)
    if not known.any():
        raise SpecError("design_line", "crosses no known terrain cell of the map")
    z = np.interp(stations, stations[known], z[known])
    window = int(round(smoothing_m / (stations[1] - stations[0])))
    if window > 1:
        pad = window // 2
        padded = np.pad(z, pad, mode="edge")
        kernel = np.ones(2 * pad + 1) / (2 * pad + 1)
        z = np.convolve(padded, kernel, mode="valid")
    return stations, z
