"""The paper's experiments in closed loop (Sect. 4): s-curve, corner, repair.

Each experiment builds its site and design with the design package
(``design.revision.compute_revision``), runs a Mission with a policy and a seed, and
returns an ExperimentResult that report.py and pictures.py turn into files.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fabrication.mission import Mission
from fabrication.policies import make_policy
from fabrication.site import SimSite
from terrain.elevation_map import ElevationMap

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
EXPERIMENTS = ("s-curve", "corner", "repair")
SNAPSHOT_EVERY = 10


class ExperimentError(ValueError):
    """Unknown experiment name or invalid experiment option."""


@dataclass
class ExperimentResult:
    """Everything the report and the pictures need."""

    name: str
    policy: str
    seed: int
    mission: Mission
    original: ElevationMap
    start_ground: ElevationMap
    snapshots: list = field(default_factory=list)  # (cycle, z float32 array)
    revisions: list = field(default_factory=list)  # (cycle, message)
    wall_time_s: float = 0.0


def _policy_for(name: str, design_line_xy: np.ndarray, **options):
    """The named policy; for ``paper`` the progression plane points from the line's end to
    its start, so the machine starts at the line's start (the northern corner, Sect. 4.1)."""
    if name == "paper" and "beta_deg" not in options:
        d = np.asarray(design_line_xy[0]) - np.asarray(design_line_xy[-1])
        options["beta_deg"] = float(np.degrees(np.arctan2(d[1], d[0])))
    return make_policy(name, **options)


def _loop(result: ExperimentResult, on_cycle, hooks=()) -> None:
    mission = result.mission
    result.snapshots.append((0, mission.site.z_m.astype(np.float32)))
    while not mission.done:
        report = mission.step()
        for hook in hooks:
            hook(report)
        if mission.cycles % SNAPSHOT_EVERY == 0 or mission.done:
            result.snapshots.append((mission.cycles, mission.site.z_m.astype(np.float32)))
        if on_cycle is not None:
            on_cycle(mission, report)


def current_map(mission: Mission, original: ElevationMap) -> ElevationMap:
    """The machine's map with never-seen cells taken from the original survey."""
    seen = mission.observed_map().z_m
    return original.with_z(np.where(np.isnan(seen), original.z_m, seen))


def s_curve(
    policy: str = "paper",
    seed: int = 0,
    *,
    on_cycle: Callable | None = None,
    rebalance_share: float = 2 / 3,
    **policy_options,
) -> ExperimentResult:
    """S-curve embankment on a sloping site, soil loss on, one re-balance at about two
    thirds of the cut (Sect. 4.1, Fig. 17)."""
    from design.revision import compute_revision
    from design.synthetic import s_curve_spec_doc, sloping_site

    start = time.perf_counter()
    spec = s_curve_spec_doc()
    original = sloping_site()
    revision = compute_revision(spec, original, original)
    site = SimSite(original)
    mission = Mission(
        site,
        revision.desired,
        revision.part,
        revision.design_line_xy,
        _policy_for(policy, revision.design_line_xy, **policy_options),
        seed,
    )
    result = ExperimentResult("s-curve", policy, seed, mission, original, original)
    result.revisions.append((0, revision.message))
    planned_cut = float(revision.volumes["cut_m3"])
    state = {"rebalanced": False}

    def rebalance(report) -> None:
        if state["rebalanced"] or mission.volume_moved_m3 < rebalance_share * planned_cut:
            return
        state["rebalanced"] = True
        new = compute_revision(spec, original, current_map(mission, original))
        mission.set_design(new.desired, new.part, new.design_line_xy)
        result.revisions.append(
            (mission.cycles, f"{new.message}: crest.height_m = {new.free_value:.3f} m")
        )

    _loop(result, on_cycle, hooks=(rebalance,))
    result.wall_time_s = time.perf_counter() - start
    return result
