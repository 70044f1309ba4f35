"""Design checks a landscape architect needs: does the swale drain, carry the storm, do the faces stand.

The swale is the functional part of the design, "functional regarding water runoff"
(paper Sect. 4.1), so every revision is checked for:

* **drainage**: the water on the desired surface (terrain.hydrology) over the footprint and
  the catchment that drains into it (terrain.hydrology.catchment_flow; the report's
  ``covered`` says where), the swale bottom's
  longitudinal profile every STATION_STEP_M, the stretches below drainage.min_grade_percent
  (flat or running backwards), where the swale discharges, and the ponds in the footprint;
  on the built (current) surface its profile and the ponds touching the footprint, from the
  survey's whole map filled once (the RevisionCache keeps it for every design of the site);
* **capacity**: per stretch, the catchment draining into the swale up to it, the design
  storm's peak flow by the rational method Q = C i A, and the bankfull capacity of the
  swale's trapezoidal section by Manning's equation Q = A R^(2/3) S^(1/2) / n (SI units);
* **stability**: each face by the infinite-slope model in the spec's soil
  (terrain.soils), dry and saturated.

The swale section: bottom width ``swale.bottom_width_m``, the side slope
``swale.side_slope_deg`` on the left and the front face ``front_face.slope_deg`` on the
right; its bankfull depth is ``swale.depth_m``, the depth below the terrain at the line
(the lower bank on a site that rises away from the embankment, as the paper's does).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from embank.design.hydraulics import manning_flow_m3_s, normal_depth_m, rational_peak_flow_m3_s
from embank.design.result import RevisionResult
from embank.design.spec import EmbankmentSpec, MeshPlanSpec, face_slopes_deg
from embank.terrain.elevation_map import ElevationMap
from embank.terrain.frame import MapFrame
from embank.terrain.hydrology import (
    SurfaceFlow,
    Window,
    catchment_flow,
    descent_end,
    filled_surface,
    ponds,
)
from embank.terrain.hydrology_ponds import WaterMap, ponds_in, water_map
from embank.terrain.parts import Part
from embank.terrain.soils import infinite_slope_factor, soil_type

if TYPE_CHECKING:
    from embank.design.revision_cache import RevisionCache

STATION_STEP_M = 0.5
BOTTOM_SAMPLES = 3  # offsets across the swale bottom; the lowest is the thalweg


@dataclass(frozen=True, eq=False)
class SwaleProfile:
    """The swale bottom along the line: (n,) stations and heights, (n - 1,) stretches between them.

    grade_percent : fall per stretch in the direction the swale drains (> 0 drains).
    direction : +1 if the swale drains towards the end of the line, -1 towards its start.
    """

    stations_m: np.ndarray
    bottom_m: np.ndarray
    xy_m: np.ndarray
    grade_percent: np.ndarray
    direction: int


@dataclass(frozen=True, eq=False)
class DesignChecks:
    """report: the JSON-ready checks; flow, profile and pond_labels for the picture.

    local_flow and local_pond_labels cover `window` of the map (the footprint and its
    catchment); ``flow`` and ``pond_labels`` are them on the whole map of `frame`.
    """

    report: dict
    local_flow: SurfaceFlow
    profile: SwaleProfile | None
    local_pond_labels: np.ndarray
    window: Window
    frame: MapFrame

    @property
    def flow(self) -> SurfaceFlow:
        """The flow on the whole map: none outside the window (no water, no accumulation)."""
        local = self.local_flow
        full = np.arange(self.frame.rows * self.frame.cols).reshape(self.frame.shape)
        to_map = full[self.window].ravel()
        receiver = np.full(full.size, -1, dtype=np.int64)
        receiver[to_map] = np.where(local.receiver >= 0, to_map[local.receiver], -1)
        filled = np.full(self.frame.shape, np.nan)
        filled[self.window] = local.filled_m
        depth = np.zeros(self.frame.shape)
        depth[self.window] = local.depth_m
        acc = np.zeros(self.frame.shape)
        acc[self.window] = local.accumulation_cells
        return SurfaceFlow(self.frame, filled, depth, receiver, acc, to_map[local.outlets])

    @property
    def pond_labels(self) -> np.ndarray:
        labels = np.zeros(self.frame.shape, dtype=self.local_pond_labels.dtype)
        labels[self.window] = self.local_pond_labels
        return labels


# --- the swale profile --------------------------------------------------------------------
def points_along(line_xy: np.ndarray, stations_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """((n, 2) points at stations_m along the polyline, (n, 2) unit tangents there)."""
    seg = np.diff(line_xy, axis=0)
    seg_len = np.hypot(seg[:, 0], seg[:, 1])
    cum = np.r_[0.0, np.cumsum(seg_len)]
    k = np.clip(np.searchsorted(cum, stations_m, side="right") - 1, 0, len(seg) - 1)
    t = (stations_m - cum[k]) / np.where(seg_len[k] > 0, seg_len[k], 1.0)
    tangent = seg[k] / np.where(seg_len[k] > 0, seg_len[k], 1.0)[:, None]
    return line_xy[k] + t[:, None] * seg[k], tangent


def swale_profile(
    surface: ElevationMap, spec: EmbankmentSpec, *, step_m: float = STATION_STEP_M
) -> SwaleProfile:
    """The lowest height across the swale bottom every step_m along the line, and its grades.

    Bilinear heights (exact on a plane) at BOTTOM_SAMPLES offsets across the bottom width; the
    lowest is the thalweg of a built surface, and on the design all are the bottom. The
    stations start and end one cell in from the ends of the line, where the swale closes.
    """
    line = np.asarray(spec.line_xy, dtype=np.float64)
    seg = np.diff(line, axis=0)
    length = float(np.hypot(seg[:, 0], seg[:, 1]).sum())
    inset = min(surface.frame.resolution_m, 0.25 * length)  # past the ends the swale closes
    n = max(2, int(math.ceil((length - 2 * inset) / step_m)) + 1)
    stations = np.linspace(inset, length - inset, n)
    xy, tangent = points_along(line, stations)
    left = np.c_[-tangent[:, 1], tangent[:, 0]]  # d < 0: the swale side
    width = spec.section.swale_bottom_width_m.at(stations)
    heights = []
    for k in range(BOTTOM_SAMPLES):
        offset = width * (k + 0.5) / BOTTOM_SAMPLES
        p = xy + offset[:, None] * left
        heights.append(surface.sample_bilinear(p[:, 0], p[:, 1]).astype(np.float64))
    bottom = np.fmin.reduce(heights)
    known = ~np.isnan(bottom)
    if known.sum() >= 2:
        bottom = np.interp(stations, stations[known], bottom[known])
    direction = -1 if bottom[-1] > bottom[0] else 1
    grade = direction * -np.diff(bottom) / np.diff(stations) * 100.0
    return SwaleProfile(stations, bottom, xy, grade, direction)


def flat_stretches(profile: SwaleProfile, min_grade_percent: float) -> list[dict]:
    """Runs of stretches with a grade below min_grade_percent: from, to, lowest grade."""
    flat = profile.grade_percent < min_grade_percent
    runs, s = [], profile.stations_m
    edges = np.flatnonzero(np.diff(np.r_[0, flat.astype(np.int8), 0]))
    for start, end in zip(edges[::2], edges[1::2], strict=True):
        runs.append(
            {
                "from_m": round(float(s[start]), 3),
                "to_m": round(float(s[end]), 3),
                "lowest_grade_percent": round(float(profile.grade_percent[start:end].min()), 3),
            }
        )
    return runs


# --- the checks ---------------------------------------------------------------------------
def design_checks(
    spec: EmbankmentSpec | MeshPlanSpec,
    revision: RevisionResult,
    *,
    current: ElevationMap | None = None,
    cache: RevisionCache | None = None,
) -> DesignChecks:
    """All checks of one revision; current (the built surface) adds its swale profile and ponds.

    cache: the engine's RevisionCache, whose station band of the line the revision made.
    The water is routed over the footprint and the catchment that drains into it only
    (``covered``): the map beyond changes nothing in the report.
    """
    drainage = spec.drainage
    site_frame = revision.desired.frame
    window, flow = catchment_flow(revision.desired, revision.part != Part.OUTSIDE)
    local = replace(
        revision,
        desired=ElevationMap(flow.frame, revision.desired.z_m[window]),
        part=revision.part[window],
    )
    found, labels = ponds(
        flow,
        min_depth_m=drainage.pond_min_depth_m,
        min_volume_m3=drainage.pond_min_volume_m3,
        mask=local.part != Part.OUTSIDE,
    )
    report: dict[str, Any] = {
        "surface": "desired",
        "settings": dict(vars(drainage)),
        "covered": _covered_report(flow.frame),
        "site": _site_report(flow),
        "ponds": [_pond_report(p, local) for p in found],
    }
    profile = None
    if isinstance(spec, EmbankmentSpec):
        profile = swale_profile(local.desired, spec)
        band = _band_in_window(spec, site_frame, window, cache)
        report["swale"] = _swale_report(spec, local, flow, profile, report["ponds"], band)
        if report["swale"]["discharge"] is not None:
            outlet = _outlet_on_site(revision.desired, window, report["swale"]["discharge"])
            report["swale"]["discharge"]["outlet"] = outlet
        report["stability"] = stability_report(spec, revision)
    else:
        report["swale"] = None
        report["stability"] = None
    if current is not None:
        if not current.frame.same_grid(site_frame):
            current = current.resampled_to(site_frame)
        report["built"] = _built_report(spec, revision, current, built_water(current, cache))
    report["counts"] = _counts(report)
    report["messages"] = _messages(report)
    return DesignChecks(report, flow, profile, labels, window, site_frame)


def _covered_report(frame: MapFrame) -> dict:
    """The block of the map the water was routed on: its bounds, cells and area."""
    x0, y0, res = float(frame.origin_x_m), float(frame.origin_y_m), float(frame.resolution_m)
    return {
        "min_x_m": round(x0, 3),
        "min_y_m": round(y0, 3),
        "max_x_m": round(x0 + frame.cols * res, 3),
        "max_y_m": round(y0 + frame.rows * res, 3),
        "cells": int(frame.rows * frame.cols),
        "area_m2": round(float(frame.rows * frame.cols * frame.cell_area_m2), 3),
    }


def _band_in_window(
    spec: EmbankmentSpec, site_frame: MapFrame, window: Window, cache: RevisionCache | None
) -> tuple[np.ndarray, np.ndarray]:
    """(flat indices in the window, stations [m]) of the cells of the line's station band
    (the site's, which the revision made and the cache holds) inside the window."""
    from embank.design.revision import spec_band

    band = spec_band(spec, site_frame, cache=cache)
    rows, cols = window
    if rows.stop - rows.start == site_frame.rows and cols.stop - cols.start == site_frame.cols:
        return band.flat, np.asarray(band.s_m)  # the window is the whole map
    row, col = np.divmod(band.flat, site_frame.cols)
    inside = (row >= rows.start) & (row < rows.stop) & (col >= cols.start) & (col < cols.stop)
    width = cols.stop - cols.start
    flat = (row[inside] - rows.start) * width + (col[inside] - cols.start)
    return flat, np.asarray(band.s_m)[inside]


def _site_report(flow: SurfaceFlow) -> dict:
    area = flow.frame.cell_area_m2
    depth = np.nan_to_num(flow.depth_m)
    outlets = []
    for cell in flow.outlets[:5]:
        x, y = flow.frame.position_of(*np.unravel_index(cell, flow.frame.shape))
        outlets.append(
            {
                "x_m": round(float(x), 3),
                "y_m": round(float(y), 3),
                "catchment_m2": round(float(flow.accumulation_cells.ravel()[cell] * area), 3),
            }
        )
    return {
        "standing_water_m3": round(float(depth.sum(dtype=np.float64) * area), 4),
        "max_depth_m": round(float(depth.max()), 4),
        "outlets": outlets,
    }


def _pond_report(pond, revision: RevisionResult) -> dict:
    from shapely.geometry import LineString, Point

    x, y = pond.deepest_xy_m
    row, col = revision.desired.frame.index_of(x, y)
    part = Part(int(revision.part[int(row), int(col)]))
    station = LineString(revision.design_line_xy).project(Point(x, y))
    return {
        "part": part.key,
        "station_m": round(float(station), 3),
        "x_m": round(x, 3),
        "y_m": round(y, 3),
        "max_depth_m": round(pond.max_depth_m, 4),
        "volume_m3": round(pond.volume_m3, 4),
        "area_m2": round(pond.area_m2, 4),
    }


def _swale_report(
    spec, revision, flow, profile: SwaleProfile, pond_reports, band: tuple[np.ndarray, np.ndarray]
) -> dict:
    drainage = spec.drainage
    s = profile.stations_m
    mid = 0.5 * (s[1:] + s[:-1])
    catchment = _swale_catchment_m2(revision, flow, profile, band)
    q = rational_peak_flow_m3_s(
        drainage.runoff_coefficient, drainage.rain_intensity_mm_h, catchment
    )
    sec = spec.section
    width, depth = sec.swale_bottom_width_m.at(mid), sec.swale_depth_m.at(mid)
    run_left = 1.0 / np.tan(np.radians(sec.swale_side_slope_deg.at(mid)))
    run_right = 1.0 / np.tan(np.radians(sec.front_slope_deg.at(mid)))
    grade = profile.grade_percent / 100.0
    capacity = manning_flow_m3_s(
        width, depth, run_left, run_right, grade=grade, manning_n=drainage.manning_n
    )
    flow_depth = normal_depth_m(
        q, width, run_left, run_right, grade=grade, manning_n=drainage.manning_n, max_m=depth
    )
    flat = profile.grade_percent < drainage.min_grade_percent
    overflow = (q > capacity) & ~flat  # a flat stretch holds water rather than carrying it
    stations = []
    for k in range(mid.size):
        status = "flat" if flat[k] else ("overflow" if overflow[k] else "ok")
        stations.append(
            {
                "station_m": round(float(mid[k]), 3),
                "bottom_m": round(float(0.5 * (profile.bottom_m[k] + profile.bottom_m[k + 1])), 4),
                "grade_percent": round(float(profile.grade_percent[k]), 3),
                "catchment_m2": round(float(catchment[k]), 3),
                "peak_flow_m3_s": round(float(q[k]), 6),
                "capacity_m3_s": round(float(capacity[k]), 6),
                "freeboard_m": None
                if np.isnan(flow_depth[k])
                else round(float(depth[k] - flow_depth[k]), 4),
                "status": status,
            }
        )
    end = -1 if profile.direction > 0 else 0
    in_swale = [p for p in pond_reports if p["part"] == Part.SWALE.key]
    stretches = flat_stretches(profile, drainage.min_grade_percent)
    return {
        "direction": "towards the end of the line"
        if profile.direction > 0
        else "towards the start of the line",
        "low_end": {
            "station_m": round(float(s[end]), 3),
            "x_m": round(float(profile.xy_m[end, 0]), 3),
            "y_m": round(float(profile.xy_m[end, 1]), 3),
            "bottom_m": round(float(profile.bottom_m[end]), 4),
        },
        "fall_m": round(float(abs(profile.bottom_m[0] - profile.bottom_m[-1])), 4),
        "discharge": _discharge(spec, revision, flow),
        "flat_stretches": stretches,
        "ponds": len(in_swale),
        "drains": not stretches and not in_swale,
        "catchment_m2": round(float(catchment.max()), 3),
        "peak_flow_m3_s": round(float(q.max()), 6),
        "min_capacity_m3_s": round(float(capacity[~flat].min()), 6) if (~flat).any() else 0.0,
        "carries_design_storm": bool(not overflow.any()),
        "stations": stations,
    }


def _discharge(spec, revision, flow: SurfaceFlow) -> dict | None:
    """Where the swale's water leaves it (and the site outlet it reaches): follow the flow
    from its most draining cell; height_m is the water level there (filled surface)."""
    from shapely.geometry import LineString, Point

    part = revision.part.ravel()
    acc = np.where(part == Part.SWALE, flow.accumulation_cells.ravel(), -1.0)
    cell = int(np.argmax(acc))
    if acc[cell] < 0:
        return None
    while flow.receiver[cell] >= 0 and part[cell] == Part.SWALE:
        cell = int(flow.receiver[cell])
    frame = flow.frame
    x, y = (float(v) for v in frame.position_of(*np.unravel_index(cell, frame.shape)))
    at = {
        "x_m": round(x, 3),
        "y_m": round(y, 3),
        "station_m": round(float(LineString(spec.line_xy).project(Point(x, y))), 3),
        "part": Part(int(part[cell])).key,
        "height_m": round(float(flow.filled_m.ravel()[cell]), 4),
    }
    while flow.receiver[cell] >= 0:
        cell = int(flow.receiver[cell])
    ox, oy = frame.position_of(*np.unravel_index(cell, frame.shape))
    at["outlet"] = {"x_m": round(float(ox), 3), "y_m": round(float(oy), 3)}  # of the block
    return at


def _outlet_on_site(site: ElevationMap, window: Window, discharge: dict) -> dict:
    """Where the swale's water leaves the site: where it leaves the block the flow covered,
    and from there down the site's steepest descent (terrain.hydrology.descent_end)."""
    frame = site.frame
    x, y = discharge["outlet"]["x_m"], discharge["outlet"]["y_m"]
    row, col = (int(v) for v in frame.index_of(x, y))
    rows, cols = window
    inner = (
        (row > rows.start or rows.start == 0)
        and (row < rows.stop - 1 or rows.stop == frame.rows)
        and (col > cols.start or cols.start == 0)
        and (col < cols.stop - 1 or cols.stop == frame.cols)
    )
    if inner:  # the block's outlet is the site's (its edge, or a hole in the map)
        return discharge["outlet"]
    end = descent_end(site, row * frame.cols + col)
    ox, oy = frame.position_of(*np.unravel_index(end, frame.shape))
    return {"x_m": round(float(ox), 3), "y_m": round(float(oy), 3)}


def _swale_catchment_m2(
    revision, flow: SurfaceFlow, profile: SwaleProfile, band: tuple[np.ndarray, np.ndarray]
) -> np.ndarray:
    """(n - 1,) area [m2] draining into the swale up to each stretch, in its direction of flow.

    Per swale cell: itself and the catchments of its donors outside the swale (the water
    it takes in sideways); summed per stretch of the station and accumulated downstream.
    band: (flat indices, stations) of the line's band on the revision's map.
    """
    band_flat, band_s_m = band
    part = revision.part.ravel()
    in_swale = np.zeros(part.size, dtype=bool)
    in_swale[band_flat[part[band_flat] == Part.SWALE]] = True
    receiver = flow.receiver
    donors = np.flatnonzero((receiver >= 0) & ~in_swale)
    donors = donors[in_swale[receiver[donors]]]
    inflow = in_swale.astype(np.float64)
    np.add.at(inflow, receiver[donors], flow.accumulation_cells.ravel()[donors])
    station_of = np.full(part.size, np.nan)
    station_of[band_flat] = band_s_m
    cells = np.flatnonzero(in_swale)
    stretch = np.clip(
        np.searchsorted(profile.stations_m, station_of[cells], side="right") - 1,
        0,
        profile.stations_m.size - 2,
    )
    per = np.bincount(stretch, weights=inflow[cells], minlength=profile.stations_m.size - 1)
    if profile.direction < 0:
        return np.cumsum(per[::-1])[::-1] * flow.frame.cell_area_m2
    return np.cumsum(per) * flow.frame.cell_area_m2


def stability_report(spec: EmbankmentSpec, revision: RevisionResult) -> dict:
    """Infinite-slope factors of safety of each face (its steepest slope), dry and saturated."""
    soil = soil_type(spec.soil.soil_type)
    st = spec.stability
    slopes = face_slopes_deg(spec.section, spec.balance)
    if revision.free_parameter == "back_face.slope_deg":
        slopes["back_face.slope_deg"] = revision.free_value + abs(
            spec.section.back_slope_deg.amplitude
        )
    faces = []
    for field, slope in slopes.items():
        dry = infinite_slope_factor(soil, slope, depth_m=st.slip_depth_m, saturated=False)
        wet = infinite_slope_factor(soil, slope, depth_m=st.slip_depth_m, saturated=True)
        worst = min(dry, wet)
        status = "unstable" if worst < 1.0 else ("warning" if worst < st.warn_below else "ok")
        faces.append(
            {
                "face": field.split(".")[0],
                "slope_deg": round(float(slope), 3),
                "factor_dry": round(dry, 3),
                "factor_saturated": round(wet, 3),
                "status": status,
            }
        )
    return {
        "soil": soil.key,
        "unit_weight_kn_m3": soil.unit_weight_kn_m3,
        "saturated_unit_weight_kn_m3": soil.saturated_unit_weight_kn_m3,
        "friction_angle_deg": soil.friction_angle_deg,
        "cohesion_kpa": soil.cohesion_kpa,
        "source": soil.source,
        "slip_depth_m": st.slip_depth_m,
        "warn_below": st.warn_below,
        "faces": faces,
        "stands": all(f["status"] == "ok" for f in faces),
    }


def built_water(built: ElevationMap, cache: RevisionCache | None = None) -> WaterMap:
    """The ponds of a built surface, its whole map filled (the water need not be routed);
    from the cache when one is given: once per survey for every design of its site."""

    def make() -> WaterMap:
        return water_map(filled_surface(built))

    return make() if cache is None else cache.built_water(built, make)


def _built_report(spec, revision: RevisionResult, current: ElevationMap, water: WaterMap) -> dict:
    """The built surface's ponds touching the footprint and its swale profile."""
    drainage = spec.drainage
    found = ponds_in(
        water,
        min_depth_m=drainage.pond_min_depth_m,
        min_volume_m3=drainage.pond_min_volume_m3,
        mask=revision.part != Part.OUTSIDE,
    )
    report: dict[str, Any] = {
        "surface": "built",
        "ponds": [_pond_report(p, revision) for p in found],
    }
    if isinstance(spec, EmbankmentSpec):
        profile = swale_profile(current, spec)
        report["flat_stretches"] = flat_stretches(profile, drainage.min_grade_percent)
        report["fall_m"] = round(float(abs(profile.bottom_m[0] - profile.bottom_m[-1])), 4)
    return report


def _counts(report: dict) -> dict:
    swale = report["swale"] or {}
    stations = swale.get("stations", [])
    faces = (report["stability"] or {}).get("faces", [])
    built = report.get("built") or {}
    return {
        "ponds": len(report["ponds"]),
        "flat_stretches": len(swale.get("flat_stretches", [])),
        "flat_stations": sum(s["status"] == "flat" for s in stations),
        "overflow_stations": sum(s["status"] == "overflow" for s in stations),
        "faces_flagged": sum(f["status"] != "ok" for f in faces),
        "built_ponds": len(built.get("ponds", [])),
        "drains": swale.get("drains"),
    }


def stops_draining(previous_drains: bool | None, drains: bool | None) -> bool:
    """The swale drained in the revision before and does not in this one."""
    return previous_drains is True and drains is False


def headline(report: dict, previous_drains: bool | None) -> dict[str, Any]:
    """What a revision's summary carries of its checks: the counts, whether the swale
    carries the design storm, and whether it stopped draining since the revision before."""
    counts = report["counts"]
    return {
        **counts,
        "carries_design_storm": (report.get("swale") or {}).get("carries_design_storm"),
        "previous_drains": previous_drains,
        "stops_draining": stops_draining(previous_drains, counts["drains"]),
    }


def headline_sentence(head: dict) -> str:
    """The headline in one line, for the CLI."""

    def yes_no(value) -> str:
        return "n/a" if value is None else ("yes" if value else "NO")

    stopped = " (it stopped draining since the design before)" if head["stops_draining"] else ""
    return (
        f"swale drains: {yes_no(head['drains'])}{stopped}; carries the design storm: "
        f"{yes_no(head['carries_design_storm'])}; ponds {head['ponds']} (built "
        f"{head['built_ponds']}), flat stretches {head['flat_stretches']}, overflowing "
        f"stations {head['overflow_stations']}, faces flagged {head['faces_flagged']}"
    )


def _messages(report: dict) -> list[str]:
    """One sentence per finding, for the CLI and the site page."""
    out = []
    swale = report["swale"]
    if swale:
        for run in swale["flat_stretches"]:
            out.append(
                f"swale flat or backwards from station {run['from_m']:.1f} m to {run['to_m']:.1f} m "
                f"(grade down to {run['lowest_grade_percent']:.2f} %)"
            )
        verdict = "carries" if swale["carries_design_storm"] else "does NOT carry"
        out.append(
            f"swale {verdict} the design storm where it drains: peak "
            f"{swale['peak_flow_m3_s'] * 1000:.1f} l/s from {swale['catchment_m2']:.0f} m2, "
            f"capacity at least {swale['min_capacity_m3_s'] * 1000:.0f} l/s"
        )
        leaves = swale["discharge"]
        if leaves:
            out.append(
                f"the swale discharges at station {leaves['station_m']:.1f} m "
                f"({leaves['x_m']:.1f}, {leaves['y_m']:.1f}) at {leaves['height_m']:.2f} m"
            )
    for surface, ponds_ in (
        ("design", report["ponds"]),
        ("built", (report.get("built") or {}).get("ponds", [])),
    ):
        for p in ponds_:
            out.append(
                f"{surface}: a {p['max_depth_m'] * 100:.0f} cm pond ({p['volume_m3']:.3f} m3) "
                f"on the {p['part']} at station {p['station_m']:.1f} m"
            )
    for f in (report["stability"] or {}).get("faces", []):
        if f["status"] != "ok":
            out.append(
                f"{f['face']} {f['slope_deg']:g} deg in {report['stability']['soil']}: factor of "
                f"safety {f['factor_dry']:.2f} dry, {f['factor_saturated']:.2f} saturated ({f['status']})"
            )
    return out
