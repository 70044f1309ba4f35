"""Where the simulated error comes from: named causes, each with its model and a switch.

The built surface misses the design because of what the process does, not because of one
input noise. Each cause below can be switched off (``ErrorCauses(tracking=False)``);
``ErrorCauses.none()`` is a machine without error sources (what is left is the straight
edge's fit, the stand pure pursuit reaches and the grid). ``SimSite(causes=None)`` keeps the
earlier model ("design + N(0, sigma)" tool noise, gain-0.5 LiDAR fusion) for comparison.

* ``tracking``: the arm's end-effector tracking. A per-stroke boom-angle error d_theta
  rotates the edge about the boom pivot: it rises d_theta x rho (rho the horizontal reach)
  and moves out d_theta x (pivot height - edge height), which on a design sloping g along
  the reach is a height error -g x that; plus a per-stroke bias. A stated model: HEAP's
  arm-tracking figures are not in the project's sources (docs/fabrication.md).
* ``localisation``: the base pose from GNSS-RTK (Sect. 2.3, item 2), one error per stand:
  about 1 cm horizontal and 1.5 cm vertical (1 sigma), RTK receiver class. The same error
  places the bucket and registers the stand's scans.
* ``cut_margin``: a dig stroke stops above the design by a share (0.5) of the planner's own
  theta+ (Eq. 2), inside the band no later plan takes; grading passes aim at the design
  (Sect. 2.3, item 5).
* ``slide``: soil steeper than the soil table's angle of repose slides (relax.py).
* ``lidar``: the roof LiDARs' height noise from the laser model of ANYbotics'
  elevation_mapping (Pomerleau et al. 2012): sigma along the beam constant, across it
  beam_constant + beam_angle x range, projected on the surface normal, so it grows with
  range and incidence; fused per cell by inverse variance (mapping.fuse_inverse_variance).

None of these values was fitted to the paper's results.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np

from embank.fabrication.errors import MachineError

CAUSES = ("tracking", "localisation", "cut_margin", "slide", "lidar")


@dataclass(frozen=True)
class CauseParams:
    """The causes' model parameters; docs/fabrication.md gives each one's source."""

    # tracking: per-stroke bias and boom-angle error (stated model, see module docstring)
    tracking_bias_sigma_m: float = 0.005
    tracking_joint_sigma_rad: float = 0.002
    boom_pivot_height_m: float = 2.0  # above the ground the machine stands on
    # localisation: GNSS-RTK class, 1 sigma per stand
    gnss_sigma_xy_m: float = 0.01
    gnss_sigma_z_m: float = 0.015
    # lidar: VLP-16 range accuracy "+-3 cm" as the along-beam sigma; beam radius from
    # elevation_mapping's laser sensor model (beam_constant + beam_angle x range)
    lidar_beam_sigma_m: float = 0.03
    lidar_beam_constant_m: float = 0.0015
    lidar_beam_angle_rad: float = 0.0015  # half of the VLP-16's 3 mrad divergence
    # a measurement further than this many sigmas from the cell's fused height replaces it
    # (the ground was dug, dumped on or slid)
    gate_sigmas: float = 2.5
    dump_prediction_sigma_m: float = 0.05  # the machine's own mound model, until scanned
    survey_sigma_m: float = 0.03  # the drone survey's variance at the start
    # cut_margin: the share of the planner's theta+ a dig stops above the design. At 1 the
    # cut ends on Eq. 2's threshold itself and the map's noise re-selects half the finished
    # cells (seed 10: 80 cycles of 0.001 m3 strokes, stuck at 0.153 m); at 0.5 it ends in
    # the middle of the planner's dead band (theta-, theta+).
    cut_margin_share: float = 0.5

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not (math.isfinite(value) and value >= 0):
                raise MachineError(f"{f.name} must be a finite number >= 0, got {value!r}")


@dataclass(frozen=True)
class ErrorCauses:
    """Which causes act; each False switches that source of error off."""

    tracking: bool = True
    localisation: bool = True
    cut_margin: bool = True
    slide: bool = True
    lidar: bool = True
    params: CauseParams = CauseParams()

    @classmethod
    def none(cls) -> ErrorCauses:
        """Every cause off."""
        return cls(tracking=False, localisation=False, cut_margin=False, slide=False, lidar=False)

    def without(self, name: str) -> ErrorCauses:
        """The same causes with ``name`` switched off."""
        if name not in CAUSES:
            raise MachineError(f"cause must be one of {', '.join(CAUSES)}, got {name!r}")
        off: dict[str, bool] = {name: False}
        return replace(self, **off)  # type: ignore[arg-type]

    def only(self, name: str) -> ErrorCauses:
        """Only ``name`` on."""
        if name not in CAUSES:
            raise MachineError(f"cause must be one of {', '.join(CAUSES)}, got {name!r}")
        on: dict[str, bool] = {name: True}
        return replace(ErrorCauses.none(), params=self.params, **on)

    def label(self) -> str:
        """'all', 'none', or the causes that are off ('-lidar,-slide')."""
        off = [c for c in CAUSES if not getattr(self, c)]
        if not off:
            return "all"
        if len(off) == len(CAUSES):
            return "none"
        return ",".join(f"-{c}" for c in off)


@dataclass(frozen=True)
class PoseError:
    """Error of the base's estimated position [m]: estimate = truth + error."""

    dx_m: float = 0.0
    dy_m: float = 0.0
    dz_m: float = 0.0


def draw_pose_error(rng: np.random.Generator, causes: ErrorCauses) -> PoseError:
    """One stand's localisation error (zero when the cause is off)."""
    if not causes.localisation:
        return PoseError()
    p = causes.params
    dx, dy = rng.normal(0.0, p.gnss_sigma_xy_m, size=2)
    return PoseError(float(dx), float(dy), float(rng.normal(0.0, p.gnss_sigma_z_m)))


def draw_tracking_error(rng: np.random.Generator, causes: ErrorCauses) -> tuple[float, float]:
    """(bias_m, boom_angle_rad) of one stroke (zeros when the cause is off)."""
    if not causes.tracking:
        return 0.0, 0.0
    p = causes.params
    return (
        float(rng.normal(0.0, p.tracking_bias_sigma_m)),
        float(rng.normal(0.0, p.tracking_joint_sigma_rad)),
    )


def tracking_error_m(
    reach_m: np.ndarray,
    slope_along_reach: np.ndarray,
    pivot_above_edge_m: np.ndarray,
    *,
    bias_m: float,
    boom_angle_rad: float,
) -> np.ndarray:
    """Height error of the cut relative to the design from a boom-angle error.

    The edge at reach rho, pivot_above_edge_m below the pivot, rotated by d_theta about it,
    moves up d_theta rho and out d_theta (pivot - edge); a design rising g per metre of
    reach is then met g d_theta (pivot - edge) higher: error = bias + d_theta (rho - g h).
    """
    return bias_m + boom_angle_rad * (
        np.asarray(reach_m) - np.asarray(slope_along_reach) * np.asarray(pivot_above_edge_m)
    )


def localisation_error_m(grad_x: np.ndarray, grad_y: np.ndarray, error: PoseError) -> np.ndarray:
    """Height error of the cut from a base position error: the bucket aimed at the
    estimated point lands at truth = estimate - error, where the design is grad . e higher
    than at the true point, and dz lower: grad . e_xy - e_z."""
    return grad_x * error.dx_m + grad_y * error.dy_m - error.dz_m
