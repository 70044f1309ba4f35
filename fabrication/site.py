"""The simulated site: true ground, bank top, the machine's fused map, the bucket and a
ledger of volumes. The one mutable object of the simulator; every change goes through
the pure functions of soil, relax and mapping, and the ledger records it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from embank.fabrication.causes import ErrorCauses, PoseError
from embank.fabrication.errors import SiteError
from embank.fabrication.machine import MachineSpec, Pose2
from embank.fabrication.mapping import LidarParams, fuse_dump, scan, scan_fused, trace_bucket
from embank.fabrication.relax import relax_around
from embank.fabrication.soil import SoilParams, Stroke, StrokeResult, dig, dump, grade
from embank.terrain.elevation_map import ElevationMap

# Room in the bucket below which it counts as full (loose m3).
BUCKET_ROOM_EPS_M3 = 1e-6


@dataclass
class Ledger:
    """Volumes so far: bank m3 dug (cut), m3 placed by dumping (fill), bank m3 lost."""

    cut_bank_m3: float = 0.0
    fill_placed_m3: float = 0.0
    lost_bank_m3: float = 0.0
    graded_m3: float = 0.0
    spoil_bank_m3: float = 0.0  # dumped at the fallback spot
    removed_ground_m3: float = 0.0  # ground volume taken by strokes (as measured on the map)
    dumped_bank_m3: float = 0.0
    delivered_m3: float = 0.0  # loose soil brought onto the site (truck)
    dumps: int = 0
    strokes: int = 0
    extra: dict = field(default_factory=dict)


class SimSite:
    """Ground truth and the machine's view of one site.

    causes : the error causes (causes.py) acting on this site and machine; None keeps the
        earlier model (tool noise N(0, tool_sigma_m), LiDAR fused with a fixed gain).
    """

    def __init__(
        self,
        ground: ElevationMap,
        *,
        spec: MachineSpec = MachineSpec(),
        soil: SoilParams = SoilParams(),
        lidar: LidarParams = LidarParams(),
        pose: Pose2 | None = None,
        bank_top: ElevationMap | None = None,
        survey_seed: int = 0,
        causes: ErrorCauses | None = ErrorCauses(),
    ) -> None:
        if not ground.valid_mask.all():
            raise SiteError("the site's ground must be known in every cell (fill holes first)")
        self.frame = ground.frame
        self.spec, self.soil, self.lidar = spec, soil, lidar
        self.causes = causes
        self.z_m = ground.z_m.astype(np.float64)
        self.bank_top_m = (
            self.z_m.copy()
            if bank_top is None
            else np.minimum(bank_top.z_m.astype(np.float64), self.z_m)
        )
        # The machine starts from the drone survey (Sect. 2.1): the ground with LiDAR noise.
        rng = np.random.default_rng(survey_seed)
        self.observed_m = self.z_m + rng.normal(0.0, lidar.sigma_m, size=self.frame.shape)
        # The map's per-cell height variance (used by the causes' inverse-variance fusion).
        survey_sigma = lidar.sigma_m if causes is None else causes.params.survey_sigma_m
        self.observed_var_m2 = np.full(self.frame.shape, survey_sigma**2)
        cx, cy = self.frame.center_m
        self.pose = pose or Pose2(cx, cy, 0.0)
        self.bucket_bank_m3 = 0.0
        self.ledger = Ledger()

    # --- views ---------------------------------------------------------------------------
    def ground_map(self) -> ElevationMap:
        return ElevationMap(self.frame, self.z_m)

    def observed_map(self) -> ElevationMap:
        return ElevationMap(self.frame, self.observed_m)

    def bucket_room_m3(self) -> float:
        """Loose m3 the bucket can still take."""
        return self.spec.bucket_volume_m3 - self.bucket_bank_m3 * self.soil.swell_factor

    def ground_volume_m3(self) -> float:
        """sum(z) x cell area: the volume above z = 0, conserved by relaxation."""
        return float(self.z_m.sum() * self.frame.cell_area_m2)

    # --- actions -------------------------------------------------------------------------
    def stroke(
        self, stroke: Stroke, desired_m: np.ndarray, *, mode: str, rng: np.random.Generator
    ) -> StrokeResult:
        """Dig or grade one stroke; the bucket gets its load (bank m3)."""
        fn = {"dig": dig, "grade": grade}.get(mode)
        if fn is None:
            raise SiteError(f"mode must be 'dig' or 'grade', got {mode!r}")
        room = self.bucket_room_m3()
        if room <= BUCKET_ROOM_EPS_M3:
            raise SiteError("the bucket is full: dump first")
        stroke = Stroke(**{**stroke.__dict__, "capacity_m3": room})
        result = fn(self.z_m, self.bank_top_m, desired_m, self.frame, stroke, self.soil)
        self.ledger.removed_ground_m3 += float(
            (self.z_m[result.window].sum() - result.z_m[result.window].sum())
            * self.frame.cell_area_m2
        )
        self.z_m, self.bank_top_m = result.z_m, result.bank_top_m
        self.bucket_bank_m3 += result.bucket_bank_m3
        self.ledger.cut_bank_m3 += result.cut_bank_m3
        self.ledger.lost_bank_m3 += result.lost_bank_m3
        if mode == "grade":
            self.ledger.graded_m3 += result.bucket_bank_m3 * self.soil.swell_factor
            self.ledger.cut_bank_m3 += result.bucket_bank_m3
        self.ledger.strokes += 1
        self.observed_m = trace_bucket(
            self.observed_m, self.z_m, result.window, result.touched, params=self.lidar, rng=rng
        )
        block = self.observed_var_m2[result.window]
        block[result.touched] = self.lidar.bucket_trace_sigma_m**2
        return result

    def dump(
        self, x_m: float, y_m: float, *, spoil: bool = False, relax_radius_m: float = 1.5
    ) -> float:
        """Empty the bucket as a mound at (x, y); returns the placed m3 (swell x bank).

        The machine knows what it dumped and where: its map gets the predicted mound
        (``mapping.fuse_dump``, relaxed on relax_radius_m) until a scan replaces it.
        """
        bank = self.bucket_bank_m3
        before = self.observed_m
        self.z_m, _ = dump(
            self.z_m, self.frame, x_m=x_m, y_m=y_m, bucket_bank_m3=bank, params=self.soil
        )
        self.observed_m = fuse_dump(
            self.observed_m,
            self.frame,
            x_m=x_m,
            y_m=y_m,
            bucket_bank_m3=bank,
            soil=self.soil,
            relax_radius_m=relax_radius_m,
            relax=self.slides,
        )
        if self.causes is not None:
            changed = self.observed_m != before
            self.observed_var_m2[changed] = self.causes.params.dump_prediction_sigma_m**2
        placed = bank * self.soil.swell_factor
        if spoil:
            self.ledger.spoil_bank_m3 += bank
        else:
            self.ledger.fill_placed_m3 += placed
        self.ledger.dumps += 1
        self.ledger.dumped_bank_m3 += bank
        self.bucket_bank_m3 = 0.0
        return placed

    def deliver(self, thickness_m: np.ndarray) -> float:
        """Loose soil brought from outside (a truck): added on top, returned in m3."""
        thickness_m = np.clip(np.asarray(thickness_m, dtype=np.float64), 0.0, None)
        if thickness_m.shape != self.z_m.shape:
            raise SiteError(f"thickness_m has shape {thickness_m.shape}, the site {self.z_m.shape}")
        self.z_m = self.z_m + thickness_m
        # The delivery is surveyed (Sect. 2.1): the machine's map knows the new piles.
        self.observed_m = np.where(thickness_m > 0, self.observed_m + thickness_m, self.observed_m)
        volume = float(thickness_m.sum() * self.frame.cell_area_m2)
        self.ledger.delivered_m3 += volume
        return volume

    @property
    def slides(self) -> bool:
        """True when soil steeper than the angle of repose slides (the slide cause)."""
        return self.causes is None or self.causes.slide

    def relax(self, x_m: float, y_m: float, radius_m: float) -> None:
        """Soil steeper than the angle of repose around (x, y) slides (relax.py)."""
        if not self.slides:
            return
        self.z_m = relax_around(
            self.z_m, self.frame, x_m=x_m, y_m=y_m, radius_m=radius_m, params=self.soil
        )
        self.bank_top_m = np.minimum(self.bank_top_m, self.z_m)

    def scan(self, rng: np.random.Generator, *, pose_error: PoseError = PoseError()) -> None:
        """One LiDAR scan from the machine's pose fused into its map."""
        if self.causes is not None:
            self.observed_m, self.observed_var_m2 = scan_fused(
                self.observed_m,
                self.observed_var_m2,
                self.z_m,
                self.frame,
                x_m=self.pose.x_m,
                y_m=self.pose.y_m,
                params=self.lidar,
                causes=self.causes,
                pose_error=pose_error,
                rng=rng,
            )
            return
        self.observed_m = scan(
            self.observed_m,
            self.z_m,
            self.frame,
            x_m=self.pose.x_m,
            y_m=self.pose.y_m,
            params=self.lidar,
            rng=rng,
        )
