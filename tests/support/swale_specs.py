"""The straight-swale embankment spec the checks' tests build on (a 0.3 m deep swale on the
left of the line, loam faces, a crest whose height balances cut and fill)."""

from __future__ import annotations


def swale_spec(points: list[list[float]]) -> dict:
    """The spec with its design line through `points` ([x, y] in site metres)."""
    return {
        "kind": "embankment",
        "design_line": {"points": points},
        "swale": {"depth_m": 0.3, "bottom_width_m": 1.0, "side_slope_deg": 20.0},
        "front_face": {"slope_deg": 30.0},
        "crest": {"height_m": 0.4, "width_m": 0.5},
        "back_face": {"slope_deg": 20.0},
        "soil": {"type": "loam", "max_slope_deg": 40.0},
        "balance": {"free_parameter": "crest.height_m", "bounds": [0.05, 2.0]},
        "extent": {"max_offset_m": 4.0},
        "drainage": {"runoff_coefficient": 0.5, "rain_intensity_mm_h": 72.0},
    }
