"""The simulated excavator behind the worker: a fabrication Mission on a simulated site.

The site's ground starts from a given map (a file, or the ``elevation`` layer of the first
desired-map message: the service's current survey), with unknown cells taken from the
desired map, then the nearest known height. Each new design revision keeps the soil as it
is (``Mission.set_design``), as the machine does when the design adapts mid-build.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from embank.terrain.elevation_map import ElevationMap
from embank.terrain.frame import MapFrame

if TYPE_CHECKING:  # fabrication.mission (scipy.ndimage) is imported once a design comes
    from embank.fabrication.machine import Pose2
    from embank.fabrication.mission import CycleReport, Mission, MissionProgress

LOGGER = logging.getLogger("embank.worker.sim")


class WorkerError(ValueError):
    """The worker cannot build what it was sent (no ground, no part layer, bad design)."""


def filled_ground(ground: ElevationMap, desired: ElevationMap) -> ElevationMap:
    """ground with its unknown cells from desired, then from the nearest known cell."""
    from scipy import ndimage

    z = np.where(np.isnan(ground.z_m), desired.z_m, ground.z_m).astype(np.float64)
    unknown = np.isnan(z)
    if unknown.all():
        raise WorkerError("neither the ground nor the desired map knows any height")
    if unknown.any():
        nearest = ndimage.distance_transform_edt(
            unknown, return_distances=False, return_indices=True
        )
        z = z[tuple(nearest)]
    return ground.with_z(z)


@dataclass(frozen=True)
class WorkerProgress:
    """What the simulated machine reports: the revision it builds, whether it still works
    on it, and its mission's progress (None before its first design)."""

    revision: int | None
    active: bool
    done: bool
    mission: MissionProgress | None = None

    def as_dict(self) -> dict[str, Any]:
        """The JSON form of the progress message: these fields and the mission's, flat."""
        doc: dict[str, Any] = {"revision": self.revision, "active": self.active, "done": self.done}
        return doc if self.mission is None else {**doc, **self.mission.as_dict()}

    @classmethod
    def from_dict(cls, doc: Mapping[str, Any]) -> WorkerProgress:
        """Read the JSON form back; a figure sent as null (NaN) reads as NaN.

        Raises KeyError, TypeError or ValueError for a document of another form.
        """
        from embank.fabrication.mission import MissionProgress

        def number(name: str) -> float:
            return math.nan if doc[name] is None else float(doc[name])

        mission = None
        if "cycles" in doc:
            mission = MissionProgress(
                cycles=int(doc["cycles"]),
                volume_moved_m3=number("volume_moved_m3"),
                mean_error_m=number("mean_error_m"),
                mean_error_map_m=number("mean_error_map_m"),
                machine_hours={str(k): float(v) for k, v in dict(doc["machine_hours"]).items()},
                driving_m=number("driving_m"),
                lost_m3=number("lost_m3"),
            )
        revision = doc["revision"]
        return cls(
            revision=None if revision is None else int(revision),
            active=bool(doc["active"]),
            done=bool(doc["done"]),
            mission=mission,
        )


def soil_changed(report: CycleReport | None) -> bool:
    """True when a cycle moved soil (a cycle that only looked leaves the ground as it was)."""
    return report is not None and (report.dug_bank_m3 > 0 or report.placed_m3 > 0)


def map_changed(before: ElevationMap | None, after: ElevationMap | None) -> bool:
    """True when the machine's map is not what it was (a scan that moved no soil still sees
    the ground anew: its map is news for the service)."""
    if after is None:
        return False
    return before is None or not before.equals(after)


def dig_once(machine: SimExcavator, *, cycles: int, max_cycles: int) -> tuple[bool, bool]:
    """One dig cycle of an active machine that has not run max_cycles (0: no limit) yet:
    (whether it stepped, whether its map changed: soil moved or a scan saw more)."""
    if not machine.active or (max_cycles and cycles >= max_cycles):
        return False, False
    before = machine.observed_map()
    moved = soil_changed(machine.step())
    return True, moved or map_changed(before, machine.observed_map())


def _check_overlap(ground: MapFrame, desired: MapFrame) -> None:
    """WorkerError naming both extents when the ground's grid misses the design's."""

    def extent(f: MapFrame) -> str:
        return f"x {f.origin_x_m:.2f}..{f.max_x_m:.2f} m, y {f.origin_y_m:.2f}..{f.max_y_m:.2f} m"

    if (
        ground.origin_x_m < desired.max_x_m
        and desired.origin_x_m < ground.max_x_m
        and ground.origin_y_m < desired.max_y_m
        and desired.origin_y_m < ground.max_y_m
    ):
        return
    raise WorkerError(
        f"the ground ({extent(ground)}, crs {ground.crs}) misses the design's grid "
        f"({extent(desired)}): is one in CRS and the other in local coordinates?"
    )


class SimExcavator:
    """One simulated machine: adopt designs, step dig cycles, report what it sees."""

    def __init__(
        self, *, ground: ElevationMap | None = None, policy: str = "lookahead", seed: int = 0
    ):
        self.ground = ground
        self.policy_name = policy
        self.seed = seed
        self.mission: Mission | None = None
        self.revision: int | None = None

    @property
    def active(self) -> bool:
        return self.mission is not None and not self.mission.done

    def set_design(
        self,
        desired: ElevationMap,
        part: ArrayLike | None,
        design_line_xy: ArrayLike,
        *,
        revision: int | None = None,
        ground_hint: ElevationMap | None = None,
    ) -> None:
        """Start the mission on the first design, re-plan on later ones (the soil stays)."""
        from embank.fabrication.mission import Mission
        from embank.fabrication.policies import make_policy
        from embank.fabrication.site import SimSite

        if part is None:
            raise WorkerError(
                "the design has no part layer: the worker needs the swale and front face"
            )
        if self.mission is None:
            ground = self.ground if self.ground is not None else ground_hint
            if ground is None:
                raise WorkerError(
                    "no ground for the simulated site: pass --ground or send an elevation layer"
                )
            if not ground.frame.same_grid(desired.frame, tol_m=1e-6):
                _check_overlap(ground.frame, desired.frame)
                ground = ground.resampled_to(desired.frame)
            site = SimSite(filled_ground(ElevationMap(desired.frame, ground.z_m), desired))
            self.mission = Mission(
                site, desired, part, design_line_xy, make_policy(self.policy_name), self.seed
            )
        else:
            self.mission.set_design(
                ElevationMap(self.mission.site.frame, desired.z_m), part, design_line_xy
            )
        self.revision = revision
        LOGGER.info("building revision %s", revision)

    def step(self) -> CycleReport | None:
        """One dig cycle, or None when there is nothing to do."""
        if self.mission is None or self.mission.done:
            return None
        return self.mission.step()

    def pose(self) -> Pose2 | None:
        """Where the machine stands (fabrication Pose2), None before its first design."""
        return None if self.mission is None else self.mission.site.pose

    def observed_map(self) -> ElevationMap | None:
        return None if self.mission is None else self.mission.observed_map()

    def progress(self) -> WorkerProgress:
        mission = self.mission
        return WorkerProgress(
            revision=self.revision,
            active=self.active,
            done=mission is not None and mission.done,
            mission=None if mission is None else mission.progress,
        )
