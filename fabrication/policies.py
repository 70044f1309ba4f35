"""Pluggable planning policies: where to dig next and where to dump.

* ``paper``: the paper's planners as published (Sect. 3.1 and 3.2, Eqs. 1 to 5): biggest
  blob, progression plane, symmetric thresholds theta+ = -theta-, dump blobs >= 0.1 m3.
  Its dig fills the bucket as far as the blob in reach allows, as the paper's
  force-controlled dig cycle does (Sect. 2.3, item 5): strokes from the same stand until
  the bucket is full or no blob worth a stroke is left in reach.
* ``lookahead``: this project's policy, aimed at the weaknesses the paper names
  (returns to finished parts, long drives, partly filled buckets, symmetric thresholds).
  For each decision it simulates, on the machine's own map and from the pose it would work
  from, a dig stroke and a grading pass at the ten best candidate attack points plus the
  paper's own Eq. 3 pick, and takes the one that puts the most soil in place for the
  driving it costs (a repositioning counts like 0.25 m3 of work, each metre 0.035 m3,
  driving back to finished parts three times dearer; a grading pass that spreads a mound
  into the hollows beside it saves the dump cycle). It takes further strokes from the same
  stand (up to four, in the approach cone) while the bucket is under 90 % full and a
  stroke brings a tenth of it, dumps in reach where a spot's deficit takes a third of the
  load, else only where the missing volume around the spot takes most of it (Eq. 5 on
  those spots, driving priced in), and uses the thresholds theta+ = 0.04 m,
  theta- = -0.02 m. It sees only the machine's map and its own soil model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np

from embank.fabrication.blobs import blob_volumes_m3
from embank.fabrication.driving_path import DrivingPath, end_pose
from embank.fabrication.errors import PolicyError
from embank.fabrication.machine import MachineSpec, Pose2
from embank.fabrication.planners_dump import dump_point
from embank.fabrication.planners_excavation import PlanPoint, error_map_m, excavation_point
from embank.fabrication.soil import SoilParams, Stroke, dig, grade
from embank.terrain.elevation_map import ElevationMap


@dataclass(frozen=True, eq=False)  # holds arrays: == is identity
class PlanContext:
    """What a policy may look at: the machine's map, the design, masks and the machine."""

    observed: ElevationMap
    desired: ElevationMap
    dig_mask: np.ndarray  # worked parts within reach of the driving path
    dump_mask: np.ndarray
    cell_s_m: np.ndarray  # arc length on the path of each cell's nearest path point
    path: DrivingPath
    pose: Pose2
    s_now_m: float
    spec: MachineSpec
    fallback_xy_m: tuple[float, float]
    stroke_desired_m: np.ndarray  # desired heights, NaN outside the design: strokes stop there

    def reach_now(self, *, dump: bool = False) -> np.ndarray:
        """Cells the arm reaches from the current pose without driving; for digging only
        those within max_approach_deg of the path's normal (Fig. 10)."""
        x_m, y_m = self.observed.frame.cell_centers()
        reach = self.spec.reachable(self.pose, x_m, y_m, dump=dump)
        if dump:
            return reach
        tangent = self.path.pose_at(self.s_now_m).heading_rad
        arm = np.arctan2(y_m - self.pose.y_m, x_m - self.pose.x_m)
        off_normal = np.abs(
            np.abs(np.remainder(arm - tangent + np.pi / 2, np.pi) - np.pi / 2) - np.pi / 2
        )
        return reach & (off_normal <= math.radians(self.spec.max_approach_deg))


def _stop_volume_ok(
    ctx: PlanContext, selected: np.ndarray, min_volume_m3: float, *, above_m: float = 0.0
) -> bool:
    """True when some blob of ``selected`` holds at least min_volume_m3 of excess over
    above_m (the planner's theta+: a dig stops there, so only that much is left to take)."""
    err = error_map_m(ctx.observed, ctx.desired) - above_m
    _, volumes = blob_volumes_m3(selected, err, ctx.observed.frame.cell_area_m2)
    return bool(volumes.size > 1 and volumes[1:].max() >= min_volume_m3)


class Policy(Protocol):
    """What the mission asks of a planning policy (``paper``, ``lookahead``)."""

    @property
    def name(self) -> str: ...

    @property
    def strokes_per_dump(self) -> int:
        """Most strokes from one stand before the bucket is emptied."""
        ...

    @property
    def bucket_full_share(self) -> float:
        """Share of the bucket's volume at which the machine stops digging and dumps."""
        ...

    def excavation_target(
        self, ctx: PlanContext, *, from_here: bool = False
    ) -> PlanPoint | None: ...

    def dump_target(
        self, ctx: PlanContext, bucket_xy_m: tuple[float, float], placed_m3: float
    ) -> PlanPoint: ...


@dataclass(frozen=True)
class PaperPolicy:
    """Eqs. 1 to 5 as published; alpha and beta set the progression plane (Eq. 3)."""

    theta_plus_m: float = 0.05
    alpha_deg: float = 15.0
    beta_deg: float = 0.0
    dump_min_blob_m3: float = 0.1
    stop_volume_m3: float = 0.01  # the loop's tolerance: no blob worth a stroke is left
    name: str = "paper"
    # The force-controlled dig cycle fills the bucket (Sect. 2.3, item 5): strokes from the
    # same stand until it is full, or no blob in reach is worth a stroke. Four strokes of a
    # 1 m x 2.5 m strip reach the bucket whenever the blob holds 5 cm of excess.
    strokes_per_dump: int = 4
    bucket_full_share: float = 0.95

    @property
    def theta_minus_m(self) -> float:
        return -self.theta_plus_m  # symmetric thresholds, Sect. 4.1

    def excavation_target(self, ctx: PlanContext, *, from_here: bool = False) -> PlanPoint | None:
        candidates = ctx.dig_mask & ctx.reach_now() if from_here else ctx.dig_mask
        err = error_map_m(ctx.observed, ctx.desired)
        with np.errstate(invalid="ignore"):
            if not _stop_volume_ok(
                ctx,
                candidates & (err > self.theta_plus_m),
                self.stop_volume_m3,
                above_m=self.theta_plus_m,
            ):
                return None
        return excavation_point(
            ctx.observed,
            ctx.desired,
            candidates=candidates,
            theta_plus_m=self.theta_plus_m,
            alpha_deg=self.alpha_deg,
            beta_deg=self.beta_deg,
        )

    def dump_target(
        self, ctx: PlanContext, bucket_xy_m: tuple[float, float], placed_m3: float
    ) -> PlanPoint:
        return dump_point(
            ctx.observed,
            ctx.desired,
            candidates=ctx.dump_mask,
            bucket_xy_m=bucket_xy_m,
            fallback_xy_m=ctx.fallback_xy_m,
            theta_minus_m=self.theta_minus_m,
            alpha_deg=self.alpha_deg,
            min_blob_volume_m3=self.dump_min_blob_m3,
        )


@dataclass(frozen=True)
class LookaheadPolicy:
    """Stroke-yield aware work along the path, several strokes per dump, theta- = -0.02 m.

    Scores are in bank m3 of work: the soil a stroke would bring (the excess over a
    bucket-sized box around the cell, capped at the bucket) minus the driving it costs, a
    repositioning counting like ``reposition_cost_m3`` and each metre driven backwards
    ``backward_factor`` times a metre forward.
    """

    # Narrower thresholds than the paper's +-0.05 m: the simulated strokes and grading
    # passes make finishing cheap, so the machine can afford to finish closer to the design
    # (how it was chosen: docs/fabrication.md; what it costs in error: docs/results.md).
    theta_plus_m: float = 0.04
    theta_minus_m: float = -0.02
    stroke_box_m: float = 1.5  # about the bucket width x stroke length of one dig
    reposition_cost_m3: float = 0.25
    drive_cost_m3_per_m: float = 0.035
    backward_factor: float = 3.0
    dump_fill_share: float = 0.6  # a dump spot must take this share of the placed volume
    dump_near_first: bool = True  # a spot in reach that takes near_fill_share comes first
    near_fill_share: float = 0.33
    alpha_deg: float = 15.0
    stop_volume_m3: float = 0.01
    # Fill the bucket from one stand (strokes in the approach cone), as the fair baseline
    # does; chosen on seed 0 of s-curve (docs/fabrication.md).
    strokes_per_dump: int = 4
    bucket_full_share: float = 0.9
    # A further stroke from the same stand must bring this share of the bucket.
    follow_min_share: float = 0.1
    lookahead_candidates: int = 10  # strokes simulated per decision
    # A stroke that would move less than this is not worth its 20 s: the machine leaves
    # tiny errors on finished parts instead of returning for them (Sect. 3.1).
    min_stroke_m3: float = 0.05
    name: str = "lookahead"

    def _drive_cost_m3(self, ctx: PlanContext, *, dump: bool = False) -> np.ndarray:
        ds = ctx.cell_s_m - ctx.s_now_m
        metres = np.nan_to_num(np.where(ds >= 0, ds, -self.backward_factor * ds), nan=1e6)
        cost = self.reposition_cost_m3 + self.drive_cost_m3_per_m * metres
        return np.where(ctx.reach_now(dump=dump), 0.0, cost)

    def _box_sum_m3(self, ctx: PlanContext, thickness_m: np.ndarray) -> np.ndarray:
        from scipy import ndimage

        frame = ctx.observed.frame
        k = max(1, int(round(self.stroke_box_m / frame.resolution_m)))
        return (
            ndimage.uniform_filter(thickness_m, size=k, mode="constant")
            * k
            * k
            * frame.cell_area_m2
        )

    def excavation_target(self, ctx: PlanContext, *, from_here: bool = False) -> PlanPoint | None:
        """The attack point whose stroke, simulated on the machine's map from the pose it
        would dig from, brings the most soil for the driving it costs."""
        err = error_map_m(ctx.observed, ctx.desired)
        candidates = ctx.dig_mask & ctx.reach_now() if from_here else ctx.dig_mask
        with np.errstate(invalid="ignore"):
            selected = candidates & (err > self.theta_plus_m)
        if not selected.any():
            return None
        err0 = np.where(candidates, np.nan_to_num(err), 0.0)
        cap = ctx.spec.bucket_volume_m3
        box_m3 = np.minimum(
            self._box_sum_m3(ctx, np.clip(err0, 0.0, ctx.spec.max_cut_depth_m)), cap
        )
        drive = self._drive_cost_m3(ctx)
        estimate = np.where(selected, box_m3 - drive + 1e-3 * ctx.observed.z_m, -np.inf)
        best, best_value = None, -np.inf
        picks = _spread_top(estimate, self.lookahead_candidates, min_cells=5)
        # The paper's own choice (Eq. 3 on the biggest blob) is always one of the candidates.
        paper = excavation_point(
            ctx.observed, ctx.desired, candidates=candidates, theta_plus_m=self.theta_plus_m
        )
        if paper is not None:
            picks.append((paper.row, paper.col))
        for row, col in picks:
            point = _plan_point(ctx, row, col, estimate[row, col])
            pose = (
                ctx.pose
                if not drive[row, col]
                else end_pose(ctx.path, (point.x_m, point.y_m), ctx.spec, near_s_m=ctx.s_now_m)
            )
            if pose is None:
                continue
            yield_m3 = predicted_stroke_m3(ctx, pose, point)
            value = min(yield_m3, cap) - drive[row, col]
            if yield_m3 >= self.min_stroke_m3 and value > best_value:
                best, best_value = replace(point, mode="dig"), value
            # A grading pass spreads a mound into the hollows around it without a dump:
            # soil put in place in 20 s instead of a 30 s dig and dump cycle.
            spread_m3, left_m3 = predicted_grade_m3(ctx, pose, point)
            value = 1.5 * spread_m3 + 0.5 * left_m3 - drive[row, col]
            if spread_m3 >= self.min_stroke_m3 and value > best_value:
                best, best_value = replace(point, mode="grade"), value
        if from_here and (best is None or best_value < self.follow_min_share * cap):
            return None
        if best is None:
            # None of the simulated strokes brings soil (the excess lies where no stroke
            # from the path reaches it well): the paper's planner still finds a blob.
            fallback = PaperPolicy(
                theta_plus_m=self.theta_plus_m, stop_volume_m3=self.min_stroke_m3
            )
            return fallback.excavation_target(ctx)
        return best

    def dump_target(
        self, ctx: PlanContext, bucket_xy_m: tuple[float, float], placed_m3: float
    ) -> PlanPoint:
        err = error_map_m(ctx.observed, ctx.desired)
        with np.errstate(invalid="ignore"):
            deficit = np.where(ctx.dump_mask & (err < self.theta_minus_m), -err, 0.0)
        room_m3 = np.minimum(self._box_sum_m3(ctx, np.nan_to_num(deficit)), placed_m3)
        need_m3 = max(self.dump_fill_share * placed_m3, 0.05)
        selected = (deficit > 0) & (room_m3 >= need_m3)
        if self.dump_near_first:
            # A spot the arm reaches from here saves two drives (there and back to the
            # excess): any deficit in reach that can take a third of the load comes first.
            near = ctx.reach_now(dump=True) & (deficit > 0)
            near &= room_m3 >= max(self.near_fill_share * placed_m3, 0.05)
            if near.any():
                selected = near
        if not selected.any():  # the paper's rule: blobs of at least 0.1 m3, else the spot
            return dump_point(
                ctx.observed,
                ctx.desired,
                candidates=ctx.dump_mask,
                bucket_xy_m=bucket_xy_m,
                fallback_xy_m=ctx.fallback_xy_m,
                theta_minus_m=-self.theta_plus_m,
            )
        # Eq. 5 on the spots that can take the load, with driving priced in height.
        x_m, y_m = ctx.observed.frame.cell_centers()
        d_m = np.hypot(x_m - bucket_xy_m[0], y_m - bucket_xy_m[1])
        mu = math.tan(math.radians(self.alpha_deg))
        drive_m = self._drive_cost_m3(ctx, dump=True) / max(placed_m3, 1e-6)
        score = ctx.observed.z_m + mu * d_m + drive_m
        return _best(ctx, selected, score, np.argmin)


def _spread_top(score: np.ndarray, count: int, *, min_cells: int):
    """Up to ``count`` (row, col) of the best finite scores, at least min_cells apart."""
    flat = np.flatnonzero(np.isfinite(score))
    order = flat[np.argsort(score.ravel()[flat])[::-1][: 50 * count]]
    picked: list[tuple[int, int]] = []
    for idx in order:
        r, c = divmod(int(idx), score.shape[1])
        if all(max(abs(r - pr), abs(c - pc)) >= min_cells for pr, pc in picked):
            picked.append((r, c))
            if len(picked) == count:
                break
    return picked


def _plan_point(ctx: PlanContext, row: int, col: int, score: float) -> PlanPoint:
    x_m, y_m = ctx.observed.frame.position_of(row, col)
    return PlanPoint(row, col, float(x_m), float(y_m), float(score))


def predicted_stroke_m3(ctx: PlanContext, pose: Pose2, point: PlanPoint) -> float:
    """Bank m3 a dig stroke from ``pose`` at ``point`` would bring, on the machine's map."""
    z, stroke = _predict_inputs(ctx, pose, point)
    result = dig(z, z, ctx.stroke_desired_m, ctx.observed.frame, stroke, _NO_LOSS)
    return result.cut_bank_m3


def predicted_grade_m3(ctx: PlanContext, pose: Pose2, point: PlanPoint) -> tuple[float, float]:
    """(m3 spread into hollows, m3 left in the bucket) of a grading pass, on the machine's map."""
    z, stroke = _predict_inputs(ctx, pose, point)
    result = grade(z, z, ctx.stroke_desired_m, ctx.observed.frame, stroke, _NO_LOSS)
    win = result.window
    moved = float(
        np.clip(z[win] - result.z_m[win], 0.0, None).sum() * ctx.observed.frame.cell_area_m2
    )
    return moved - result.bucket_bank_m3, result.bucket_bank_m3


def _predict_inputs(ctx: PlanContext, pose: Pose2, point: PlanPoint):
    spec = ctx.spec
    r = pose.distance_to(point.x_m, point.y_m)
    stroke = Stroke(
        (point.x_m, point.y_m),
        (pose.x_m, pose.y_m),
        spec.bucket_width_m,
        min(spec.stroke_length_m, max(r - spec.reach_min_m, 0.3)),
        spec.max_cut_depth_m,
        spec.bucket_volume_m3,
        0.0,
    )
    z = ctx.observed.z_m.astype(np.float64)
    return np.where(np.isnan(z), ctx.desired.z_m, z), stroke


_NO_LOSS = SoilParams(swell_factor=1.0, loss_fraction=0.0)


def _argbest(ctx: PlanContext, selected: np.ndarray, score: np.ndarray, arg) -> PlanPoint | None:
    """The best-scoring selected cell (arg: np.argmin or np.argmax), None when none is selected."""
    return _best(ctx, selected, score, arg) if selected.any() else None


def _best(ctx: PlanContext, selected: np.ndarray, score: np.ndarray, arg) -> PlanPoint:
    """The best-scoring selected cell; selected holds at least one cell."""
    bad = -np.inf if arg is np.argmax else np.inf
    score = np.where(selected, score, bad)
    row, col = divmod(int(arg(score)), score.shape[1])
    x_m, y_m = ctx.observed.frame.position_of(row, col)
    return PlanPoint(row, col, float(x_m), float(y_m), float(score[row, col]))


POLICIES = {"paper": PaperPolicy, "lookahead": LookaheadPolicy}


def make_policy(name: str, **options: float | int | str) -> Policy:
    """A policy by name ('paper' or 'lookahead') with optional parameter overrides."""
    if name not in POLICIES:
        raise PolicyError(f"policy must be one of {sorted(POLICIES)}, got {name!r}")
    return POLICIES[name](**options)
