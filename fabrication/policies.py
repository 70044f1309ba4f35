"""Pluggable planning policies: where to dig next and where to dump.

* ``paper``: the paper's planners as published (Sect. 3.1 and 3.2, Eqs. 1 to 5): biggest
  blob, progression plane, symmetric thresholds theta+ = -theta-, dump blobs >= 0.1 m3.
* ``lookahead``: this project's policy, aimed at the weaknesses the paper names. It keeps
  a work front along the driving path and finishes what the arm reaches from where the
  machine stands before driving on (order work along the path, no returns to finished
  parts for blobs too small to matter); it fills the bucket with several strokes from one
  stand before a dump (plans more than one stroke per cycle); and it uses theta- = 0 as the
  paper suggests, dumping only where the missing volume can take most of a bucket.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fabrication.blobs import blob_volumes_m3
from fabrication.driving_path import DrivingPath
from fabrication.machine import MachineSpec, Pose2
from fabrication.planners_dump import dump_point
from fabrication.planners_excavation import PlanPoint, error_map_m, excavation_point
from terrain.elevation_map import ElevationMap


class PolicyError(ValueError):
    """Unknown policy name or invalid policy parameter."""


@dataclass(frozen=True)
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

    def reach_now(self, *, dump: bool = False) -> np.ndarray:
        """Cells the arm reaches from the current pose without driving."""
        x_m, y_m = self.observed.frame.cell_centers()
        return self.spec.reachable(self.pose, x_m, y_m, dump=dump)


def _stop_volume_ok(ctx: PlanContext, selected: np.ndarray, min_volume_m3: float) -> bool:
    """True when some blob of ``selected`` holds at least min_volume_m3 of excess."""
    err = error_map_m(ctx.observed, ctx.desired)
    _, volumes = blob_volumes_m3(selected, err, ctx.observed.frame.cell_area_m2)
    return bool(volumes.size > 1 and volumes[1:].max() >= min_volume_m3)


@dataclass(frozen=True)
class PaperPolicy:
    """Eqs. 1 to 5 as published; alpha and beta set the progression plane (Eq. 3)."""

    theta_plus_m: float = 0.05
    alpha_deg: float = 15.0
    beta_deg: float = 0.0
    dump_min_blob_m3: float = 0.1
    stop_volume_m3: float = 0.01  # the loop's tolerance: no blob worth a stroke is left
    name: str = "paper"
    strokes_per_dump: int = 1

    @property
    def theta_minus_m(self) -> float:
        return -self.theta_plus_m  # symmetric thresholds, Sect. 4.1

    def excavation_target(self, ctx: PlanContext, *, from_here: bool = False) -> PlanPoint | None:
        candidates = ctx.dig_mask & ctx.reach_now() if from_here else ctx.dig_mask
        err = error_map_m(ctx.observed, ctx.desired)
        with np.errstate(invalid="ignore"):
            if not _stop_volume_ok(
                ctx, candidates & (err > self.theta_plus_m), self.stop_volume_m3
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

    def dump_target(self, ctx: PlanContext, bucket_xy_m, placed_m3: float) -> PlanPoint:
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
    """Work front along the path, several strokes per dump, theta- = 0 (see module doc)."""

    theta_plus_m: float = 0.05
    theta_minus_m: float = 0.0
    alpha_deg: float = 15.0
    min_blob_m3: float = 0.03  # excess blobs smaller than this are not worth a drive
    dump_fill_share: float = 0.6  # a dump blob must miss this share of the placed volume
    drive_cost_m_per_m: float = 0.3  # score penalty [m of height] per metre of driving
    backward_factor: float = 3.0  # driving back to finished parts costs this much more
    stop_volume_m3: float = 0.01
    strokes_per_dump: int = 3
    bucket_full_share: float = 0.7
    name: str = "lookahead"

    def _drive_m(self, ctx: PlanContext, *, dump: bool = False) -> np.ndarray:
        ds = ctx.cell_s_m - ctx.s_now_m
        cost = np.where(ds >= 0, ds, -self.backward_factor * ds)
        return np.where(ctx.reach_now(dump=dump), 0.0, np.nan_to_num(cost, nan=1e6))

    def excavation_target(self, ctx: PlanContext, *, from_here: bool = False) -> PlanPoint | None:
        err = error_map_m(ctx.observed, ctx.desired)
        candidates = ctx.dig_mask & ctx.reach_now() if from_here else ctx.dig_mask
        with np.errstate(invalid="ignore"):
            selected = candidates & (err > self.theta_plus_m)
        labels, volumes = blob_volumes_m3(selected, err, ctx.observed.frame.cell_area_m2)
        if volumes.size <= 1 or volumes[1:].max() < self.stop_volume_m3:
            return None
        keep = volumes >= min(self.min_blob_m3, volumes[1:].max())
        keep[0] = False
        selected = keep[labels]
        score = ctx.observed.z_m - self.drive_cost_m_per_m * self._drive_m(ctx)
        return _argbest(ctx, selected, score, np.argmax)

    def dump_target(self, ctx: PlanContext, bucket_xy_m, placed_m3: float) -> PlanPoint:
        err = error_map_m(ctx.observed, ctx.desired)
        with np.errstate(invalid="ignore"):
            selected = ctx.dump_mask & (err < self.theta_minus_m)
        labels, volumes = blob_volumes_m3(selected, err, ctx.observed.frame.cell_area_m2)
        keep = volumes >= max(0.1, self.dump_fill_share * placed_m3)
        keep[0] = False
        selected = keep[labels]
        if not selected.any():
            return dump_point(
                ctx.observed,
                ctx.desired,
                candidates=np.zeros_like(selected),
                bucket_xy_m=bucket_xy_m,
                fallback_xy_m=ctx.fallback_xy_m,
            )
        x_m, y_m = ctx.observed.frame.cell_centers()
        d_m = np.hypot(x_m - bucket_xy_m[0], y_m - bucket_xy_m[1])
        mu = math.tan(math.radians(self.alpha_deg))
        score = err + mu * d_m + self.drive_cost_m_per_m * self._drive_m(ctx, dump=True)
        return _argbest(ctx, selected, score, np.argmin)


def _argbest(ctx: PlanContext, selected: np.ndarray, score: np.ndarray, arg) -> PlanPoint | None:
    if not selected.any():
        return None
    bad = -np.inf if arg is np.argmax else np.inf
    score = np.where(selected, score, bad)
    row, col = divmod(int(arg(score)), score.shape[1])
    x_m, y_m = ctx.observed.frame.position_of(row, col)
    return PlanPoint(row, col, float(x_m), float(y_m), float(score[row, col]))


POLICIES = {"paper": PaperPolicy, "lookahead": LookaheadPolicy}


def make_policy(name: str, **options):
    """A policy by name ('paper' or 'lookahead') with optional parameter overrides."""
    if name not in POLICIES:
        raise PolicyError(f"policy must be one of {sorted(POLICIES)}, got {name!r}")
    return POLICIES[name](**options)
