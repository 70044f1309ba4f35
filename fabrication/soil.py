"""Soil on a height map: dig and grade strokes, dumping, relaxation to the angle of repose.

Volume convention (the design's too: placed = swell x bank):
* ``z_m`` is the ground surface; ``bank_top_m`` the top of undisturbed (bank) soil, so a
  cell holds ``max(z - bank_top, 0)`` of loose, placed soil above bank soil.
* The bucket holds **bank m3**. Digging bank soil puts its volume in the bucket as is;
  digging loose soil puts ``loose / swell`` in it. Dumping places ``swell x bank`` m3.
* A fraction of every dig (soil loss, paper Sect. 4.1) is pushed towards and under the
  machine, out of the design: it leaves the map and is returned as ``lost_bank_m3``.
* Relaxation moves ground volume between cells and conserves sum(z) exactly.

All functions are pure: they return new arrays and never change their inputs. They work
on a window around the stroke, so a cycle costs milliseconds on a 1e5-cell site.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from embank.fabrication.causes import PoseError, localisation_error_m, tracking_error_m
from embank.fabrication.errors import SoilError
from embank.fabrication.tool import edge_floor_m, tool_offset_m
from embank.terrain.frame import MapFrame
from embank.terrain.soils import DEFAULT_SOIL, SoilType, soil_type


@dataclass(frozen=True)
class SoilParams:
    """Soil of the simulated site; see docs/fabrication.md for each value's source.

    soil: the site's entry of the soil table (terrain.soils), the one the design checks
    read too; the angle of repose is the table's, never a number of its own here.
    """

    swell_factor: float = 1.05
    soil: SoilType = soil_type(DEFAULT_SOIL)
    loss_fraction: float = 0.03
    relax_iterations: int = 60

    def __post_init__(self) -> None:
        if not self.swell_factor >= 1.0:
            raise SoilError(f"swell_factor must be >= 1, got {self.swell_factor!r}")
        if not 0.0 < self.repose_deg < 90.0:
            raise SoilError(f"soil.repose_deg must lie in (0, 90), got {self.repose_deg!r}")
        if not 0.0 <= self.loss_fraction < 1.0:
            raise SoilError(f"loss_fraction must lie in [0, 1), got {self.loss_fraction!r}")

    @property
    def repose_deg(self) -> float:
        """Angle of repose [deg] of the site's soil, from the soil table."""
        return self.soil.repose_deg


@dataclass(frozen=True)
class Stroke:
    """A bucket stroke from the point of attack toward the machine (or a given direction)."""

    attack_xy_m: tuple[float, float]
    toward_xy_m: tuple[float, float]
    width_m: float
    length_m: float
    max_depth_m: float
    capacity_m3: float  # loose m3 the bucket can hold
    # Tool accuracy (tool.py): the floor is the straight edge fitted to the desired
    # surface + floor_offset_m + floor_trend_m * (2 s / length - 1) at station s.
    floor_offset_m: float = 0.0
    floor_trend_m: float = 0.0
    # Error causes (causes.py), all zero by default: a dig stops margin_m above the design
    # (cut_margin); the boom-angle error rotates the edge about the pivot at pivot_z_m
    # over the stand (toward_xy_m; tracking); the base's position error (localisation).
    margin_m: float = 0.0
    boom_angle_rad: float = 0.0
    pivot_z_m: float = 0.0
    pose_dx_m: float = 0.0
    pose_dy_m: float = 0.0
    pose_dz_m: float = 0.0


@dataclass(frozen=True, eq=False)  # holds arrays: == is identity
class StrokeResult:
    """New ground, new bank top, what the bucket holds and what was lost (bank m3)."""

    z_m: np.ndarray
    bank_top_m: np.ndarray
    bucket_bank_m3: float
    lost_bank_m3: float
    cut_bank_m3: float
    window: tuple[slice, slice]
    touched: np.ndarray  # bool mask over the window: cells the bucket passed


def window_around(frame: MapFrame, x_m: float, y_m: float, radius_m: float):
    """Row and column slices of the cells within a square of half-size radius_m."""
    res = frame.resolution_m
    c0 = int(math.floor((x_m - radius_m - frame.origin_x_m) / res))
    r0 = int(math.floor((y_m - radius_m - frame.origin_y_m) / res))
    n = int(math.ceil(2 * radius_m / res)) + 1
    rs = slice(max(r0, 0), min(max(r0 + n, 0), frame.rows))
    cs = slice(max(c0, 0), min(max(c0 + n, 0), frame.cols))
    return rs, cs


def _strip(frame: MapFrame, stroke: Stroke):
    ax, ay = stroke.attack_xy_m
    ux, uy = stroke.toward_xy_m[0] - ax, stroke.toward_xy_m[1] - ay
    norm = math.hypot(ux, uy)
    if norm < 1e-9:
        raise SoilError("toward_xy_m must differ from attack_xy_m")
    ux, uy = ux / norm, uy / norm
    win = window_around(frame, ax, ay, stroke.length_m + stroke.width_m)
    rows = np.arange(win[0].start, win[0].stop)
    cols = np.arange(win[1].start, win[1].stop)
    x_m, y_m = frame.position_of(rows[:, None], cols[None, :])
    s_m = (x_m - ax) * ux + (y_m - ay) * uy
    l_m = -(x_m - ax) * uy + (y_m - ay) * ux
    half = 0.5 * max(stroke.width_m, frame.resolution_m)
    inside = (s_m >= -0.5 * frame.resolution_m) & (s_m <= stroke.length_m) & (np.abs(l_m) <= half)
    return win, s_m, l_m, inside, x_m, y_m


def _floor_target_m(
    desired_win: np.ndarray, s_m, l_m, inside, stroke: Stroke, res: float, x_m, y_m, *, dig: bool
):
    """Where the edge goes: the straight edge fitted to the design plus the tool's error
    and the error causes (a dig's margin, tracking, localisation); +inf (no cut) outside
    the strip or where the design says no cut (NaN)."""
    edge = edge_floor_m(desired_win, s_m, l_m, inside, bin_m=res)
    offset = tool_offset_m(s_m, stroke.length_m, stroke.floor_offset_m, stroke.floor_trend_m)
    if dig:
        offset = offset + stroke.margin_m
    located = stroke.pose_dx_m or stroke.pose_dy_m or stroke.pose_dz_m
    if stroke.boom_angle_rad or located:
        gy, gx = (np.nan_to_num(g) for g in np.gradient(desired_win, res))
        if located:
            pose = PoseError(stroke.pose_dx_m, stroke.pose_dy_m, stroke.pose_dz_m)
            offset = offset + localisation_error_m(gx, gy, pose)
        if stroke.boom_angle_rad:
            sx, sy = stroke.toward_xy_m
            reach = np.maximum(np.hypot(x_m - sx, y_m - sy), 1e-9)
            along = (gx * (x_m - sx) + gy * (y_m - sy)) / reach
            offset = offset + tracking_error_m(
                reach,
                along,
                stroke.pivot_z_m - np.nan_to_num(edge),
                bias_m=0.0,
                boom_angle_rad=stroke.boom_angle_rad,
            )
    return np.nan_to_num(edge + offset, nan=np.inf)


def _check_stroke(stroke: Stroke) -> None:
    for name in ("width_m", "length_m", "max_depth_m", "capacity_m3"):
        if not getattr(stroke, name) > 0:
            raise SoilError(f"{name} must be > 0, got {getattr(stroke, name)!r}")


def dig(z_m, bank_top_m, desired_m, frame: MapFrame, stroke: Stroke, params: SoilParams):
    """Dig one stroke: cut cells in stroke order down to the bucket's straight edge fitted
    to the design plus the tool's error (tool.py; never deeper than max_depth_m per stroke)
    until the bucket is full.

    Parameters
    ----------
    z_m, bank_top_m, desired_m : float64 ndarrays (rows, cols); desired NaN means "no cut".

    Returns
    -------
    StrokeResult; loose-equivalent dug = capacity when enough excess soil lies in the strip.
    """
    _check_stroke(stroke)
    win, s_m, l_m, inside, x_m, y_m = _strip(frame, stroke)
    z = z_m[win]
    bank = bank_top_m[win]
    target = _floor_target_m(
        desired_m[win], s_m, l_m, inside, stroke, frame.resolution_m, x_m, y_m, dig=True
    )
    floor = np.maximum(target, z - stroke.max_depth_m)
    cut = np.where(inside, np.maximum(z - floor, 0.0), 0.0)
    loose = np.maximum(z - bank, 0.0)
    swell = params.swell_factor
    # Loose-equivalent volume of each cell's cut: loose part as is, bank part swollen.
    loose_part = np.minimum(cut, loose)
    loose_eq = (loose_part + (cut - loose_part) * swell) * frame.cell_area_m2
    need = stroke.capacity_m3 / (1.0 - params.loss_fraction)
    share = _take_in_order(loose_eq.ravel(), s_m.ravel(), need).reshape(cut.shape)
    cut = cut * share
    new_z = z - cut
    loose_cut = np.minimum(cut, loose)
    dug_bank = float((loose_cut / swell + (cut - loose_cut)).sum() * frame.cell_area_m2)
    lost = dug_bank * params.loss_fraction
    z_out = np.array(z_m, dtype=np.float64)
    bank_out = np.array(bank_top_m, dtype=np.float64)
    z_out[win] = new_z
    bank_out[win] = np.minimum(bank, new_z)
    return StrokeResult(z_out, bank_out, dug_bank - lost, lost, dug_bank, win, inside)


def _take_in_order(volume: np.ndarray, order_key: np.ndarray, need: float) -> np.ndarray:
    """Fraction of each cell taken when cells are emptied in order until ``need`` is met."""
    order = np.argsort(order_key, kind="stable")
    v = volume[order]
    before = np.concatenate([[0.0], np.cumsum(v)[:-1]])
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = np.where(v > 0, np.clip((need - before) / v, 0.0, 1.0), 0.0)
    share = np.empty_like(frac)
    share[order] = frac
    return share


def grade(z_m, bank_top_m, desired_m, frame: MapFrame, stroke: Stroke, params: SoilParams):
    """A grading pass: the bucket scrapes excess above desired + offset into its load and
    spreads its load into cells below it, bin by bin along the stroke (Jud et al. 2019).

    What is left in the bucket at the end is returned in bank m3 (no soil loss: grading
    pushes loose soil). Ground volume is conserved exactly: its change = -bucket x swell.
    """
    _check_stroke(stroke)
    win, s_m, l_m, inside, x_m, y_m = _strip(frame, stroke)
    z = z_m[win].copy()
    bank = bank_top_m[win]
    target = _floor_target_m(
        desired_m[win], s_m, l_m, inside, stroke, frame.resolution_m, x_m, y_m, dig=False
    )
    area = frame.cell_area_m2
    swell = params.swell_factor
    res = frame.resolution_m
    bins = np.where(inside, np.floor((s_m + 0.5 * res) / res), -1).astype(np.int64)
    carried = 0.0
    for b in range(int(bins.max()) + 1 if inside.any() else 0):
        cells = bins == b
        excess = np.where(cells, np.clip(z - target, 0.0, stroke.max_depth_m), 0.0)
        room = stroke.capacity_m3 - carried
        total = excess.sum() * area
        if total > 0 and room > 0:
            excess *= min(1.0, room / total)
            z -= excess
            carried += float(excess.sum() * area)
        deficit = np.where(cells & np.isfinite(target), np.clip(target - z, 0.0, None), 0.0)
        need = deficit.sum() * area
        if need > 0 and carried > 0:
            put = min(carried, need)
            z += deficit * (put / need)
            carried -= put
    z_out = np.array(z_m, dtype=np.float64)
    bank_out = np.array(bank_top_m, dtype=np.float64)
    z_out[win] = z
    bank_out[win] = np.minimum(bank, z)
    # A grading load is loose soil pushed by the bucket: bank m3 = loose / swell, so that
    # dumping it places exactly what was scraped.
    return StrokeResult(z_out, bank_out, carried / swell, 0.0, 0.0, win, inside)


def dump(
    z_m,
    frame: MapFrame,
    *,
    x_m: float,
    y_m: float,
    bucket_bank_m3: float,
    params: SoilParams,
    radius_m: float = 0.8,
):
    """Place swell x bucket_bank_m3 as a cone of radius radius_m centred on (x, y).

    Returns (new z_m, window). The placed volume is exact: sum(dz) x area = swell x bank.
    """
    if not bucket_bank_m3 >= 0:
        raise SoilError(f"bucket_bank_m3 must be >= 0, got {bucket_bank_m3!r}")
    win = window_around(frame, x_m, y_m, radius_m + frame.resolution_m)
    rows = np.arange(win[0].start, win[0].stop)
    cols = np.arange(win[1].start, win[1].stop)
    cx, cy = frame.position_of(rows[:, None], cols[None, :])
    weight = np.maximum(radius_m - np.hypot(cx - x_m, cy - y_m), 0.0)
    if weight.sum() <= 0:
        r, c = frame.index_of(x_m, y_m)
        weight = np.zeros(weight.shape)
        weight[int(r) - win[0].start, int(c) - win[1].start] = 1.0
    placed = params.swell_factor * bucket_bank_m3
    z_out = np.array(z_m, dtype=np.float64)
    z_out[win] += weight * (placed / (weight.sum() * frame.cell_area_m2))
    return z_out, win
