"""The closed loop: plan -> drive -> dig -> dump -> map, one cycle per ``step()``.

This is the binding interface of the excavator worker (docs/ARCHITECTURE.md)::

    mission = Mission(site, desired, part, design_line_xy, policy, seed)
    while not mission.done:
        report = mission.step()
    mission.set_design(desired, part, design_line_xy)   # a new revision: keep the soil
    mission.observed_map()                               # what the LiDARs see
    mission.progress                                     # cycles, volumes, error, hours
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from embank.fabrication.causes import PoseError, draw_pose_error, draw_tracking_error
from embank.fabrication.clock import MachineClock
from embank.fabrication.driving_path import (
    design_driving_path,
    distance_to_path_m,
    end_pose,
)
from embank.fabrication.errors import MissionError
from embank.fabrication.planners_excavation import PlanPoint
from embank.fabrication.policies import PlanContext, Policy
from embank.fabrication.pure_pursuit import follow_path
from embank.fabrication.reach import (
    DUMP_PARTS,
    REACHABLE_PARTS,
    WORK_ZONES,
    dump_zone_mask,
    reachable_mask,
)
from embank.fabrication.site import BUCKET_ROOM_EPS_M3, SimSite
from embank.fabrication.soil import Stroke
from embank.fabrication.tool import stroke_error_draw
from embank.terrain.elevation_map import ElevationMap
from embank.terrain.parts import WORKED_PARTS, Part


@dataclass(frozen=True)
class MissionConfig:
    """Loop options (not machine or soil physics)."""

    stroke_mode: str = "dig"  # "dig" (force-controlled digging) or "grade" (Sect. 4.2)
    # Where the machine may dump (reach.py, WORK_ZONES): "paper" only on cells of
    # dump_parts it digs and is measured on, within reach_max_m of the driving path
    # (Sect. 3: "the excavator cannot reach the back face"); "dump-reach", the earlier
    # zone kept for comparison, on dump_parts and the back face out to dump_reach_max_m.
    work_zone: str = "paper"
    dump_parts: tuple[int, ...] = DUMP_PARTS
    max_cycles: int = 2000
    patience_cycles: int = 80  # stop when the error has not improved by 1 mm for this long
    relax_radius_m: float = 1.5  # margin around a stroke or a mound that relaxation covers
    clearance_m: float = 1.5
    fallback_xy_m: tuple[float, float] | None = None
    # Parts the machine works and is measured on, where the arm reaches them from the
    # driving path (reach.py); the corner's plans are all front face.
    reach_parts: tuple[int, ...] = REACHABLE_PARTS

    def __post_init__(self) -> None:
        if self.work_zone not in WORK_ZONES:
            raise MissionError(
                f"work_zone must be one of {', '.join(WORK_ZONES)}, got {self.work_zone!r}"
            )


@dataclass(frozen=True)
class CycleReport:
    """What one cycle did, in the order it happened."""

    cycle: int
    strokes: int
    attack_xy_m: tuple[float, float] | None
    dump_xy_m: tuple[float, float] | None
    dump_fallback: bool
    dug_bank_m3: float
    placed_m3: float
    lost_bank_m3: float
    driving_m: float
    seconds: dict = field(default_factory=dict)
    mean_error_m: float = float("nan")
    done: bool = False


@dataclass(frozen=True)
class MissionProgress:
    """Where a mission stands: its cycles, the soil it moved, its error and machine time."""

    cycles: int
    volume_moved_m3: float  # bank volume dug
    mean_error_m: float  # on the true ground, over the reachable parts (NaN: none known)
    mean_error_map_m: float  # the same on the machine's own map (Sect. 4)
    machine_hours: Mapping[str, float]  # hours per activity plus "total"
    driving_m: float
    lost_m3: float  # bank volume lost on the way

    def as_dict(self) -> dict[str, Any]:
        """The fields by name (machine_hours a plain dict)."""
        return {**asdict(self), "machine_hours": dict(self.machine_hours)}


class Mission:
    """A steppable fabrication mission on a simulated site."""

    def __init__(
        self,
        site: SimSite,
        desired: ElevationMap,
        part,
        design_line_xy,
        policy: Policy,
        seed: int = 0,
        *,
        config: MissionConfig = MissionConfig(),
        extra_work_mask: np.ndarray | None = None,
    ) -> None:
        self.site, self.policy, self.config = site, policy, config
        self.rng = np.random.default_rng(seed)
        self.clock = MachineClock()
        self.cycles = 0
        self.driving_m = 0.0
        self.volume_moved_m3 = 0.0
        # Placed m3 by the part label of the dump point ("spoil": the fallback spot).
        self.placed_by_part_m3: dict[str, float] = {}
        self.done = False
        self._best_error = math.inf
        self._best_cycle = 0
        self.set_design(desired, part, design_line_xy, extra_work_mask=extra_work_mask)
        self.site.pose = self.path.pose_at(0.0)
        # The base's localisation error, one per stand (causes.py).
        self.pose_error = self._draw_pose_error()
        self.site.scan(self.rng, pose_error=self.pose_error)

    # --- design ---------------------------------------------------------------------------
    def set_design(
        self,
        desired: ElevationMap,
        part,
        design_line_xy,
        *,
        extra_work_mask: np.ndarray | None = None,
    ) -> None:
        """Adopt a new revision: re-plan the path and masks on it; the soil stays.

        extra_work_mask : optional bool (rows, cols), cells outside the worked parts the
            machine may still dig and dump on when in reach (finished plans of a sequence);
            they neither place the driving path nor count in the mission's error.
        """
        if not desired.frame.same_grid(self.site.frame):
            raise MissionError("the desired map must lie on the site's grid")
        part = np.asarray(part, dtype=np.uint8)
        if part.shape != desired.frame.shape:
            raise MissionError(f"part has shape {part.shape}, the map has {desired.frame.shape}")
        extra = np.zeros(part.shape, dtype=bool)
        if extra_work_mask is not None:
            extra = np.asarray(extra_work_mask, dtype=bool)
            if extra.shape != part.shape:
                raise MissionError(
                    f"extra_work_mask has shape {extra.shape}, the map has {part.shape}"
                )
            extra = extra & desired.valid_mask
        worked = np.isin(part, WORKED_PARTS) & desired.valid_mask
        if not worked.any():
            raise MissionError("the design has no swale or front-face cell to work")
        self.desired, self.part, self.worked_mask = desired, part, worked
        self.design_line_xy = np.asarray(design_line_xy, dtype=np.float64)
        x_m, y_m = self.site.frame.cell_centers()
        self.path = design_driving_path(
            desired, part, self.design_line_xy, self.site.spec, clearance_m=self.config.clearance_m
        )
        dist = distance_to_path_m(self.path.xy_m, x_m, y_m)
        self.reach_mask = (
            reachable_mask(
                self.site.frame,
                part,
                self.path.xy_m,
                reach_max_m=self.site.spec.reach_max_m,
                parts=self.config.reach_parts,
            )
            & desired.valid_mask
        )
        self.dig_mask = self.reach_mask | (extra & (dist <= self.site.spec.reach_max_m))
        self.dump_mask = (
            dump_zone_mask(
                part,
                dist,
                self.reach_mask,
                zone=self.config.work_zone,
                dump_parts=self.config.dump_parts,
                spec=self.site.spec,
                extra=extra,
            )
            & desired.valid_mask
        )
        self.cell_s_m = self._cell_arc_lengths(x_m, y_m, self.dig_mask | self.dump_mask)
        # Outside the design a stroke only picks up loose soil lying over 3 cm above the
        # untouched site (spill); it never cuts the site itself or the driving path.
        inside = self.dig_mask | self.dump_mask
        self._stroke_desired_m = np.where(
            inside, desired.z_m.astype(np.float64), desired.z_m.astype(np.float64) + 0.03
        )
        self._stroke_desired_m[(~inside) & (dist < self.config.clearance_m)] = np.nan
        dz = np.gradient(desired.z_m.astype(np.float64), self.site.frame.resolution_m)
        self._normal_factor = 1.0 / np.sqrt(
            1.0 + np.nan_to_num(dz[0]) ** 2 + np.nan_to_num(dz[1]) ** 2
        )
        self._fallback = self.config.fallback_xy_m or self._default_fallback()
        self.done = False
        self._best_error, self._best_cycle = math.inf, self.cycles

    def _cell_arc_lengths(self, x_m, y_m, mask) -> np.ndarray:
        import shapely

        out = np.full(mask.shape, np.nan)
        pts = shapely.points(x_m[mask], y_m[mask])
        out[mask] = shapely.line_locate_point(self.path.line, pts)
        return out

    def _default_fallback(self) -> tuple[float, float]:
        """A spoil spot beyond the start of the path, away from the design."""
        start = self.path.xy_m[0]
        pose = self.path.pose_at(0.0)
        f = self.site.frame
        x = start[0] - 3.0 * math.cos(pose.heading_rad)
        y = start[1] - 3.0 * math.sin(pose.heading_rad)
        return (
            min(max(x, f.origin_x_m + 0.5), f.max_x_m - 0.5),
            min(max(y, f.origin_y_m + 0.5), f.max_y_m - 0.5),
        )

    # --- views ----------------------------------------------------------------------------
    def observed_map(self) -> ElevationMap:
        return self.site.observed_map()

    def error_now_m(self) -> np.ndarray:
        """True signed normal error of the ground against the desired surface."""
        return (self.site.z_m - self.desired.z_m) * self._normal_factor

    def error_map_now_m(self) -> np.ndarray:
        """Signed normal error of the machine's own map (NaN where it has no value)."""
        return (self.site.observed_m - self.desired.z_m) * self._normal_factor

    def mean_error_m(self) -> float:
        """Mean absolute normal error of the true ground over the reachable parts."""
        return float(np.abs(self.error_now_m()[self.reach_mask]).mean())

    def mean_error_map_m(self) -> float:
        """The same on the machine's own map, as the paper measured (Sect. 4)."""
        return float(np.nanmean(np.abs(self.error_map_now_m()[self.reach_mask])))

    @property
    def progress(self) -> MissionProgress:
        return MissionProgress(
            cycles=self.cycles,
            volume_moved_m3=float(self.volume_moved_m3),
            mean_error_m=self.mean_error_m(),
            mean_error_map_m=self.mean_error_map_m(),
            machine_hours=self.clock.hours(),
            driving_m=float(self.driving_m),
            lost_m3=float(self.site.ledger.lost_bank_m3),
        )

    def _context(self) -> PlanContext:
        pose = self.site.pose
        return PlanContext(
            self.site.observed_map(),
            self.desired,
            self.dig_mask,
            self.dump_mask,
            self.cell_s_m,
            self.path,
            pose,
            self.path.arc_length_of(pose.x_m, pose.y_m),
            self.site.spec,
            self._fallback,
            self._stroke_desired_m,
        )

    # --- the cycle ------------------------------------------------------------------------
    def step(self) -> CycleReport:
        """One plan-drive-dig-dump-map cycle."""
        if self.done:
            raise MissionError("the mission is done; set a new design to continue")
        before = self.clock.seconds()
        target = self.policy.excavation_target(self._context())
        if target is None:
            return self._finish()
        drive_m = self._drive_to(target)
        if drive_m is None:
            return self._finish()
        attack = (target.x_m, target.y_m)
        dug, lost, strokes = self._strokes(target)
        placed, dump_xy, fallback = 0.0, None, False
        if self.site.bucket_bank_m3 > 1e-9:
            placed, dump_xy, fallback, more = self._dump(attack)
            drive_m += more
        self.site.scan(self.rng, pose_error=self.pose_error)
        self.cycles += 1
        self.volume_moved_m3 += dug
        err = self.mean_error_m()
        # The loop stops on what the machine knows: its own map's error (Sect. 4).
        self._check_progress(self.mean_error_map_m())
        seconds = {k: v - before[k] for k, v in self.clock.seconds().items()}
        return CycleReport(
            self.cycles,
            strokes,
            attack,
            dump_xy,
            fallback,
            dug,
            placed,
            lost,
            drive_m,
            seconds,
            err,
            self.done,
        )

    def _finish(self) -> CycleReport:
        self.done = True
        return CycleReport(
            self.cycles, 0, None, None, False, 0.0, 0.0, 0.0, 0.0, {}, self.mean_error_m(), True
        )

    def _check_progress(self, err: float) -> None:
        if err < self._best_error - 1e-3:
            self._best_error, self._best_cycle = err, self.cycles
        if (
            self.cycles - self._best_cycle >= self.config.patience_cycles
            or self.cycles >= self.config.max_cycles
        ):
            self.done = True

    def _drive_to(self, target: PlanPoint, *, dump: bool = False) -> float | None:
        """Drive along the path to the end pose for the target; metres driven or None."""
        spec = self.site.spec
        if spec.reachable(self.site.pose, target.x_m, target.y_m, dump=dump) and (
            dump or self._approach_ok(target)
        ):
            return 0.0
        s_now = self.path.arc_length_of(self.site.pose.x_m, self.site.pose.y_m)
        r_max = spec.dump_reach_max_m if dump else spec.reach_max_m
        goal = end_pose(
            self.path, (target.x_m, target.y_m), spec, near_s_m=s_now, reach_max_m=r_max
        )
        if goal is None:
            return None
        s_goal = self.path.arc_length_of(goal.x_m, goal.y_m)
        if abs(s_goal - s_now) < 0.1:
            self.site.pose = goal
            self.pose_error = self._draw_pose_error()
            return 0.0
        section = self.path.section(s_now, s_goal)
        result = follow_path(
            section,
            self.site.pose,
            speed_m_s=spec.drive_speed_m_s,
            wheel_base_m=spec.wheel_base_m,
            max_steer_rad=spec.max_steer_rad,
            reverse=s_goal < s_now,
        )
        # The machine stands where pure pursuit brought it: its tracking error and goal
        # tolerance move the stand, and the strokes start from there.
        self.site.pose = result.end_pose
        self.pose_error = self._draw_pose_error()
        self.clock.add("drive", result.time_s + spec.reposition_time_s)
        self.driving_m += result.distance_m
        return result.distance_m

    def _approach_ok(self, target: PlanPoint) -> bool:
        """True when the arm's direction to the target is within max_approach_deg of the
        path's normal at the stand (the arm works orthogonally to the line, Fig. 10)."""
        pose = self.site.pose
        tangent = self.path.pose_at(self.path.arc_length_of(pose.x_m, pose.y_m)).heading_rad
        arm = math.atan2(target.y_m - pose.y_m, target.x_m - pose.x_m)
        off_normal = abs(abs(math.remainder(arm - tangent, math.pi)) - math.pi / 2)
        return off_normal <= math.radians(self.site.spec.max_approach_deg)

    def _strokes(self, first: PlanPoint) -> tuple[float, float, int]:
        """One stroke at the target, then more from the same stand while the policy wants."""
        spec, site = self.site.spec, self.site
        dug = lost = 0.0
        strokes = 0
        target: PlanPoint | None = first
        while target is not None:
            r = site.pose.distance_to(target.x_m, target.y_m)
            length = min(spec.stroke_length_m, max(r - spec.reach_min_m, 0.3))
            stroke = self._stroke(target, length)
            # A grading-only experiment grades; otherwise the policy may ask for a pass.
            mode = self.config.stroke_mode
            if mode == "dig" and target.mode is not None:
                mode = target.mode
            result = site.stroke(stroke, self._stroke_desired_m, mode=mode, rng=self.rng)
            self.clock.add(
                "grade" if mode == "grade" else "dig",
                spec.grade_time_s if mode == "grade" else spec.dig_time_s,
            )
            dug += result.cut_bank_m3 if mode == "dig" else result.bucket_bank_m3
            lost += result.lost_bank_m3
            strokes += 1
            # Relax the strip and a margin around it: the only cells the stroke changed.
            mx = target.x_m + 0.5 * length * (site.pose.x_m - target.x_m) / max(r, 1e-9)
            my = target.y_m + 0.5 * length * (site.pose.y_m - target.y_m) / max(r, 1e-9)
            site.relax(mx, my, self.config.relax_radius_m + 0.5 * length)
            # Stop when the policy has its strokes, its share of the bucket, or the bucket
            # has no room left (site.stroke refuses a full bucket).
            full = 1.0 - site.bucket_room_m3() / spec.bucket_volume_m3
            if (
                strokes >= self.policy.strokes_per_dump
                or full >= self.policy.bucket_full_share
                or site.bucket_room_m3() <= BUCKET_ROOM_EPS_M3
            ):
                break
            target = self.policy.excavation_target(self._context(), from_here=True)
        return dug, lost, strokes

    def _draw_pose_error(self) -> PoseError:
        causes = self.site.causes
        return PoseError() if causes is None else draw_pose_error(self.rng, causes)

    def _stroke(self, target: PlanPoint, length_m: float) -> Stroke:
        """The stroke at the target from the current stand, with its error: the earlier
        model's tool noise (site.causes None) or the causes' (causes.py)."""
        spec, site = self.site.spec, self.site
        geometry = (
            (target.x_m, target.y_m),
            (site.pose.x_m, site.pose.y_m),
            spec.bucket_width_m,
            length_m,
            spec.max_cut_depth_m,
            spec.bucket_volume_m3,
        )
        causes = site.causes
        if causes is None:
            return Stroke(
                *geometry, *stroke_error_draw(self.rng, spec.tool_sigma_m, spec.tool_within_share)
            )
        bias, boom = draw_tracking_error(self.rng, causes)
        r, c = site.frame.index_of(site.pose.x_m, site.pose.y_m)
        ground = float(
            site.z_m[
                min(max(int(r), 0), site.frame.rows - 1), min(max(int(c), 0), site.frame.cols - 1)
            ]
        )
        # The planner's own margin (Eq. 2): a dig stops inside the band no plan takes.
        theta = float(getattr(self.policy, "theta_plus_m", 0.0))
        margin = causes.params.cut_margin_share * theta if causes.cut_margin else 0.0
        return Stroke(
            *geometry,
            floor_offset_m=bias,
            margin_m=max(margin, 0.0),
            boom_angle_rad=boom,
            pivot_z_m=ground + causes.params.boom_pivot_height_m,
            pose_dx_m=self.pose_error.dx_m,
            pose_dy_m=self.pose_error.dy_m,
            pose_dz_m=self.pose_error.dz_m,
        )

    def _dump(self, bucket_xy) -> tuple[float, tuple[float, float], bool, float]:
        site, spec = self.site, self.site.spec
        placed_m3 = site.bucket_bank_m3 * site.soil.swell_factor
        point = self.policy.dump_target(self._context(), bucket_xy, placed_m3)
        driven = 0.0
        if not spec.reachable(site.pose, point.x_m, point.y_m, dump=True):
            driven = self._drive_to(point, dump=True) or 0.0
        a1 = math.atan2(bucket_xy[1] - site.pose.y_m, bucket_xy[0] - site.pose.x_m)
        a2 = math.atan2(point.y_m - site.pose.y_m, point.x_m - site.pose.x_m)
        swing = abs(math.remainder(a2 - a1, 2 * math.pi))
        placed = site.dump(
            point.x_m, point.y_m, spoil=point.fallback, relax_radius_m=self.config.relax_radius_m
        )
        key = "spoil" if point.fallback else Part(int(self.part[point.row, point.col])).key
        self.placed_by_part_m3[key] = self.placed_by_part_m3.get(key, 0.0) + placed
        self.clock.add("dump", spec.dump_time_s + spec.swing_time_s_per_rad * swing)
        site.relax(point.x_m, point.y_m, self.config.relax_radius_m)
        return placed, (point.x_m, point.y_m), point.fallback, driven
