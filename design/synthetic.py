"""Synthetic sites for examples, tests and benchmarks: the paper's S-curve case on a sloping plane."""

from __future__ import annotations

import numpy as np

from terrain.elevation_map import ElevationMap
from terrain.frame import MapFrame

SITE_SIZE_M = (36.0, 30.0)  # x, y


def s_curve_line(*, vertices: int = 41) -> np.ndarray:
    """An S-shaped design line about 20 m long (Sect. 4.1), (vertices, 2) site coordinates."""
    t = np.linspace(0.0, 1.0, vertices)
    x = 10.0 + 15.0 * t + 1.5 * np.sin(2 * np.pi * t)
    y = 7.0 + 14.0 * t - 2.5 * np.sin(2 * np.pi * t)
    return np.c_[x, y]


def sloping_site(
    *,
    resolution_m: float = 0.1,
    slope_x: float = -0.04,
    slope_y: float = 0.03,
    base_m: float = 450.0,
    size_m: tuple[float, float] = SITE_SIZE_M,
) -> ElevationMap:
    """A plane rising to the north-west with undulations of a few cm, on a frame of size_m (x, y) from (0, 0).

    North-west is the swale side of the S-curve line, so the swale catches the runoff (Sect. 4.1).
    """
    cols = int(round(size_m[0] / resolution_m))
    rows = int(round(size_m[1] / resolution_m))
    frame = MapFrame(0.0, 0.0, resolution_m, rows, cols)

    def height(x, y):
        return base_m + slope_x * x + slope_y * y + 0.03 * np.sin(x / 3.1) * np.cos(y / 2.3)

    return ElevationMap.from_function(frame, height)


def s_curve_spec_doc(line_xy: np.ndarray | None = None) -> dict:
    """The S-curve spec (examples/s-curve.json holds the same) with its design line."""
    line = s_curve_line() if line_xy is None else line_xy
    return {
        "name": "s-curve",
        "kind": "embankment",
        "design_line": {"points": np.round(line, 4).tolist()},
        "swale": {"depth_m": 0.45, "bottom_width_m": 1.3, "side_slope_deg": 20.0},
        "front_face": {"slope_deg": 33.7},
        "crest": {
            "height_m": {
                "value": 0.7,
                "sine": {"amplitude": 0.1, "wavelength_m": 20.0, "phase_rad": 0.0},
            },
            "width_m": {
                "value": 0.6,
                "sine": {"amplitude": 0.2, "wavelength_m": 20.0, "phase_rad": 1.5708},
            },
        },
        "back_face": {"slope_deg": 25.0},
        "soil": {"swell_factor": 1.05, "max_slope_deg": 40.0},
        "balance": {"free_parameter": "crest.height_m", "bounds": [0.1, 2.5]},
        "rebalance": {"locked_parts": ["swale", "front_face"]},
        "extent": {"max_offset_m": 8.0, "terrain_smoothing_m": 1.0},
    }
