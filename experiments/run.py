"""The paper's experiments in closed loop (Sect. 4): s-curve, corner, repair.

* ``s-curve``: the paper's S-curve (examples/s-curve-paper.json): concave and wide first,
  convex and tight second, the machine starting at the concave end; one re-balance.
* ``s-curve-symmetric``: the earlier symmetric line (examples/s-curve.json).
* ``corner``: two mesh plans in sequence, grading truck-dumped loose soil (Sect. 4.2).
* ``repair``: the corner built, a stretch torn down with the simulator's own soil
  operations, surveyed, and repaired by the machine (Sect. 4.2's demonstration).

Each experiment builds its site and design with the design package
(``design.revision.compute_revision``), runs a Mission with a policy and a seed, and
returns an ExperimentResult that report.py and pictures.py turn into files.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from embank.examples import example_spec, examples_dir
from embank.fabrication.causes import ErrorCauses
from embank.fabrication.errors import FabricationError
from embank.fabrication.machine import MachineSpec
from embank.fabrication.mission import CycleReport, Mission, MissionConfig
from embank.fabrication.policies import Policy, make_policy
from embank.fabrication.site import SimSite
from embank.fabrication.soil import SoilParams
from embank.terrain.elevation_map import ElevationMap
from embank.terrain.soils import soil_type

if TYPE_CHECKING:
    from embank.design.spec_fields import SpecDocument

EXAMPLES = examples_dir()
EXPERIMENTS = ("s-curve", "s-curve-symmetric", "corner", "repair")
SNAPSHOT_EVERY = 10
# Every error cause on (causes.py); None runs the earlier model.
DEFAULT_CAUSES = ErrorCauses()


class ExperimentError(FabricationError):
    """Unknown experiment name or invalid experiment option."""


OnCycle = Callable[[Mission, CycleReport], object]  # after each cycle, for progress bars
PolicyOption = float | int | str  # a policy parameter's value (fabrication.policies)


@dataclass
class ExperimentResult:
    """Everything the report and the pictures need."""

    name: str
    policy: str
    seed: int
    mission: Mission
    original: ElevationMap
    start_ground: ElevationMap
    eval_part: np.ndarray | None = None  # parts the report measures (default: the mission's)
    snapshots: list = field(default_factory=list)  # (cycle, z float32 array)
    revisions: list = field(default_factory=list)  # (cycle, message)
    extra: dict = field(default_factory=dict)  # experiment-specific figures for the report
    wall_time_s: float = 0.0


def _policy_for(name: str, design_line_xy: np.ndarray, **options: PolicyOption) -> Policy:
    """The named policy; for ``paper`` the progression plane points from the line's end to
    its start, so the machine starts at the line's start (the northern corner, Sect. 4.1)."""
    if name == "paper" and "beta_deg" not in options:
        d = np.asarray(design_line_xy[0]) - np.asarray(design_line_xy[-1])
        options["beta_deg"] = float(np.degrees(np.arctan2(d[1], d[0])))
    return make_policy(name, **options)


def _loop(
    result: ExperimentResult,
    on_cycle: OnCycle | None,
    hooks: Iterable[Callable[[CycleReport], None]] = (),
    max_cycles: int | None = None,
) -> None:
    mission = result.mission
    result.snapshots.append((0, mission.site.z_m.astype(np.float32)))
    while not mission.done and (max_cycles is None or mission.cycles < max_cycles):
        report = mission.step()
        for hook in hooks:
            hook(report)
        if mission.cycles % SNAPSHOT_EVERY == 0 or mission.done:
            result.snapshots.append((mission.cycles, mission.site.z_m.astype(np.float32)))
        if on_cycle is not None:
            on_cycle(mission, report)


def site_soil(doc: SpecDocument, *, base_dir: Path | None = None) -> SoilParams:
    """The simulated site's soil: the spec's ``soil.type`` (clay by default) from the soil
    table, with the spec's swell factor, so the simulator and the design read one soil."""
    from embank.design.spec import parse_spec

    soil = parse_spec(doc, base_dir=base_dir).soil
    return SoilParams(swell_factor=soil.swell_factor, soil=soil_type(soil.soil_type))


def excess_m3(mission: Mission) -> float:
    """Soil above the desired surface on the worked cells, as the machine's map shows it."""
    err = mission.observed_map().z_m.astype(np.float64) - mission.desired.z_m
    err = np.where(mission.dig_mask, np.nan_to_num(err), 0.0)
    return float(np.clip(err, 0.0, None).sum() * mission.site.frame.cell_area_m2)


def current_map(mission: Mission, original: ElevationMap) -> ElevationMap:
    """The machine's map with never-seen cells taken from the original survey."""
    seen = mission.observed_map().z_m
    return original.with_z(np.where(np.isnan(seen), original.z_m, seen))


def s_curve(
    policy: str = "paper",
    seed: int = 0,
    *,
    on_cycle: OnCycle | None = None,
    max_cycles: int | None = None,
    rebalance_share: float = 2 / 3,
    work_zone: str = "paper",
    causes: ErrorCauses | None = DEFAULT_CAUSES,
    spec: MachineSpec | None = None,
    soil: SoilParams | None = None,
    **policy_options: PolicyOption,
) -> ExperimentResult:
    """The paper's S-curve (examples/s-curve-paper.json) on a sloping site, soil loss on,
    one re-balance at about two thirds of the cut (Sect. 4.1, Fig. 17). spec and soil
    replace the machine's and the spec's soil (the sensitivity study)."""
    return _s_curve_run(
        "s-curve",
        example_spec("s-curve-paper.json"),
        policy,
        seed,
        on_cycle=on_cycle,
        max_cycles=max_cycles,
        rebalance_share=rebalance_share,
        work_zone=work_zone,
        causes=causes,
        spec_machine=spec,
        soil=soil,
        **policy_options,
    )


def s_curve_symmetric(
    policy: str = "paper",
    seed: int = 0,
    *,
    on_cycle: OnCycle | None = None,
    max_cycles: int | None = None,
    rebalance_share: float = 2 / 3,
    work_zone: str = "paper",
    causes: ErrorCauses | None = DEFAULT_CAUSES,
    **policy_options: PolicyOption,
) -> ExperimentResult:
    """The earlier symmetric S-curve (examples/s-curve.json, 3.6 m radius in both halves)."""
    return _s_curve_run(
        "s-curve-symmetric",
        example_spec("s-curve.json"),
        policy,
        seed,
        on_cycle=on_cycle,
        max_cycles=max_cycles,
        rebalance_share=rebalance_share,
        work_zone=work_zone,
        causes=causes,
        spec_machine=None,
        soil=None,
        **policy_options,
    )


def _s_curve_run(
    name: str,
    spec: SpecDocument,
    policy: str = "paper",
    seed: int = 0,
    *,
    on_cycle: OnCycle | None = None,
    max_cycles: int | None = None,
    rebalance_share: float = 2 / 3,
    work_zone: str = "paper",
    causes: ErrorCauses | None = DEFAULT_CAUSES,
    spec_machine: MachineSpec | None = None,
    soil: SoilParams | None = None,
    **policy_options: PolicyOption,
) -> ExperimentResult:
    """An S-curve embankment on the sloping site, soil loss on, one re-balance."""
    from embank.design.revision import compute_revision
    from embank.design.synthetic import sloping_site

    start = time.perf_counter()
    original = sloping_site()
    revision = compute_revision(spec, original, original)
    # The drone survey's noise is the run's own (the corner's is too).
    site = SimSite(
        original,
        spec=spec_machine or MachineSpec(),
        soil=soil or site_soil(spec),
        survey_seed=seed,
        causes=causes,
    )
    mission = Mission(
        site,
        revision.desired,
        revision.part,
        revision.design_line_xy,
        _policy_for(policy, revision.design_line_xy, **policy_options),
        seed,
        config=MissionConfig(work_zone=work_zone),
    )
    result = ExperimentResult(name, policy, seed, mission, original, original)
    result.revisions.append((0, revision.message))
    start_excess = excess_m3(mission)
    state = {"rebalanced": False}

    def rebalance(report: CycleReport) -> None:
        # "Roughly after two-thirds of the fabrication" (Sect. 4.1): two thirds of the
        # excess soil the machine saw at the start is gone from its map.
        if state["rebalanced"] or excess_m3(mission) > (1 - rebalance_share) * start_excess:
            return
        state["rebalanced"] = True
        new = compute_revision(spec, original, current_map(mission, original))
        # For the record only: the same re-balance on the true ground at this moment.
        truth = compute_revision(spec, original, original.with_z(mission.site.z_m))
        mission.set_design(new.desired, new.part, new.design_line_xy)
        result.revisions.append(
            (
                mission.cycles,
                f"{new.message}: crest.height_m = {new.free_value:.3f} m on the machine's map"
                f" ({truth.free_value:.3f} m on the true ground)",
            )
        )

    _loop(result, on_cycle, hooks=(rebalance,), max_cycles=max_cycles)
    result.wall_time_s = time.perf_counter() - start
    return result


def corner(
    policy: str = "paper",
    seed: int = 0,
    *,
    on_cycle: OnCycle | None = None,
    max_cycles: int | None = None,
    work_zone: str = "paper",
    causes: ErrorCauses | None = DEFAULT_CAUSES,
    **policy_options: PolicyOption,
) -> ExperimentResult:
    """Two-faced corner from two mesh plans in sequence, grading loose truck-dumped soil
    (Sect. 4.2): the second plan becomes active once the first is complete."""
    from embank.design.revision import compute_revision
    from embank.terrain.parts import Part

    start = time.perf_counter()
    doc = json.loads((EXAMPLES / "corner.json").read_text())
    original = corner_site()
    heights = _plans_heights(doc, original)
    soil = site_soil(doc, base_dir=EXAMPLES)
    # The truck brings each plan's soil when the machine starts on that plan.
    ground = truck_piles(original, heights[0], seed=seed, soil=soil)
    revision = compute_revision(doc, original, ground, base_dir=EXAMPLES)
    # All of the soil above the original ground is loose, dumped from a truck.
    site = SimSite(ground, bank_top=original, survey_seed=seed, soil=soil, causes=causes)
    config = MissionConfig(
        stroke_mode="grade",
        work_zone=work_zone,
        dump_parts=(Part.FRONT_FACE,),
        reach_parts=(Part.FRONT_FACE,),
    )
    desired, part, line = plan_design(original, heights, 0)
    mission = Mission(
        site, desired, part, line, _policy_for(policy, line, **policy_options), seed, config=config
    )
    result = ExperimentResult(
        "corner",
        policy,
        seed,
        mission,
        original,
        ground,
        eval_part=np.where(part > 0, 2, 0).astype(np.uint8),
    )
    result.revisions.append((0, revision.message))
    state = {"active": 0}

    def next_plan(report: CycleReport) -> None:
        # The machine switches to the next plan once it has finished the active one.
        if not mission.done or state["active"] + 1 >= len(heights):
            return
        status = compute_revision(doc, original, current_map(mission, original), base_dir=EXAMPLES)
        state["active"] += 1
        k = state["active"]
        piles = truck_piles(original, heights[k], seed=seed + 1000 * k, soil=soil)
        piles = piles.z_m - original.z_m
        mission.site.deliver(piles.astype(np.float64))
        desired, part, line = plan_design(original, heights, k)
        # Finished plans stay workable: soil the new plan pushes onto them is taken back.
        mission.set_design(desired, part, line, extra_work_mask=part == 3)
        result.eval_part = np.where(part > 0, 2, 0).astype(np.uint8)
        result.revisions.append(
            (
                mission.cycles,
                f"plan {state['active'] + 1} of {len(heights)} "
                f"active (design status: {status.message})",
            )
        )

    _loop(result, on_cycle, hooks=(next_plan,), max_cycles=max_cycles)
    result.wall_time_s = time.perf_counter() - start
    return result


def corner_site(*, resolution_m: float = 0.1, base_m: float = 449.8) -> ElevationMap:
    """Flat ground around the corner plans of examples/ (toe lines y = 12 and x = 14)."""
    from embank.terrain.frame import MapFrame

    frame = MapFrame(6.0, 4.0, resolution_m, 240, 240)
    return ElevationMap(frame, np.full(frame.shape, base_m))


def plan_design(
    original: ElevationMap, heights: list[np.ndarray], active: int
) -> tuple[ElevationMap, np.ndarray, np.ndarray]:
    """(desired, part, line) with plans 0..active built and only the active one worked;
    finished plans are labelled CREST so the machine neither digs nor dumps there."""
    from embank.fabrication.driving_path import face_line_xy
    from embank.terrain.parts import Part

    z = original.z_m.astype(np.float64)
    part = np.zeros(original.frame.shape, dtype=np.uint8)
    for k, zk in enumerate(heights[: active + 1]):
        covered = ~np.isnan(zk)
        z = np.where(covered, zk, z)
        part[covered] = Part.FRONT_FACE if k == active else Part.CREST
    # A plan's design line (design.mesh_plan.plan_line_xy) is its main axis, which the
    # mitre tilts; the machine drives along the toe: the line across the plan's face.
    cells = ~np.isnan(heights[active])
    x_m, y_m = original.frame.cell_centers()
    gy = np.gradient(z, original.frame.resolution_m, axis=0)
    gx = np.gradient(z, original.frame.resolution_m, axis=1)
    line = face_line_xy(np.c_[x_m[cells], y_m[cells]], -np.c_[gx[cells], gy[cells]])
    return original.with_z(z), part, line


def _plans_heights(doc: dict, original: ElevationMap) -> list[np.ndarray]:
    """Desired heights of each plan (NaN outside it), rasterised from the example's meshes
    (face 1 the eastern leg, face 2 the northern one, sharing the mitre's diagonal)."""
    from embank.design.mesh_plan import rasterize_mesh
    from embank.design.spec import MeshPlanSpec, parse_spec

    spec = parse_spec(doc, base_dir=EXAMPLES)
    if not isinstance(spec, MeshPlanSpec):
        raise ExperimentError(f"the corner's spec must be mesh plans, got {type(spec).__name__}")
    return [rasterize_mesh(original.frame, p.vertices_m, p.faces) for p in spec.plans]


def truck_piles(
    original: ElevationMap,
    plan_z: np.ndarray,
    *,
    seed: int,
    soil: SoilParams,
    pile_m3: float = 4.0,
    extra_share: float = 1.03,
    edge_margin_m: float = 2.0,
) -> ElevationMap:
    """A plan's fill volume dumped by a truck as piles on the plan, relaxed to the soil's
    angle of repose (the soil of Sect. 4.2 was "loose soil dumped from a truck")."""
    from embank.fabrication.relax import relax_block

    frame = original.frame
    rng = np.random.default_rng(seed)
    from scipy import ndimage

    dz = np.clip(np.nan_to_num(plan_z - original.z_m, nan=0.0), 0.0, None)
    total = extra_share * float(dz.sum() * frame.cell_area_m2)
    # The truck tips its loads on the crest, clear of the plan's edges: a pile of pile_m3
    # relaxed at the repose angle r spreads (3 V / (pi tan r))^(1/3) from its centre, 1.76 m
    # for 4 m3 of clay (35 deg), so centres keep edge_margin_m from the plan's edge and the
    # soil stays on the plan (tipped at the edge, 1 to 4 m3 of a plan's 21.7 m3 slid off
    # it, out of the machine's worked part, and the plan could not be finished).
    edge_m = ndimage.distance_transform_edt(~np.isnan(plan_z)) * frame.resolution_m
    covered = np.flatnonzero(((dz > 0.9 * dz.max()) & (edge_m >= edge_margin_m)).ravel())
    if covered.size == 0:
        covered = np.flatnonzero(dz.ravel() > 0.9 * dz.max())
    count = max(1, int(round(total / pile_m3)))
    centres = rng.choice(covered, size=count, replace=False)
    x_m, y_m = frame.cell_centers()
    weight = np.zeros(frame.shape)
    for idx in centres:
        r, c = divmod(int(idx), frame.cols)
        weight += np.maximum(1.2 - np.hypot(x_m - x_m[r, c], y_m - y_m[r, c]), 0.0)
    z = original.z_m.astype(np.float64) + weight * (total / (weight.sum() * frame.cell_area_m2))
    z = relax_block(z, resolution_m=frame.resolution_m, repose_deg=soil.repose_deg, iterations=400)
    return original.with_z(z)


# The torn stretch of the repair: the middle of plan 2 (the northern leg, toe x = 14 m).
REPAIR_STRETCH_Y_M = (16.0, 19.0)
REPAIR_TOE_X_M = 14.0


def repair(
    policy: str = "paper",
    seed: int = 0,
    *,
    on_cycle: OnCycle | None = None,
    max_cycles: int | None = None,
    work_zone: str = "paper",
    causes: ErrorCauses | None = DEFAULT_CAUSES,
    **policy_options: PolicyOption,
) -> ExperimentResult:
    """The corner built by the machine, a 3 m stretch of its northern leg torn down by
    shovel passes (crest dug down by up to 0.4 m, thrown in front of the toe), surveyed,
    and repaired by the machine (Sect. 4.2's demonstration)."""
    from embank.fabrication.teardown import tear_down
    from embank.terrain.parts import Part

    start = time.perf_counter()
    built = corner(
        policy,
        seed,
        on_cycle=None,
        max_cycles=max_cycles,
        work_zone=work_zone,
        causes=causes,
        **policy_options,
    )
    site0, frame = built.mission.site, built.mission.site.frame
    doc = json.loads((EXAMPLES / "corner.json").read_text())
    original = built.original
    heights = _plans_heights(doc, original)
    desired, part, line = plan_design(original, heights, len(heights) - 1)
    floor = np.maximum(original.z_m, desired.z_m - 0.4)
    torn = tear_down(
        site0.z_m,
        site0.bank_top_m,
        floor,
        frame,
        repair_passes(),
        soil=replace(site0.soil, loss_fraction=0.0),
    )
    # The drone surveys the torn site (Sect. 2.1): a new map, the machine's knowledge reset.
    ground = original.with_z(torn.z_m)
    site = SimSite(
        ground,
        bank_top=original.with_z(torn.bank_top_m),
        survey_seed=seed + 500,
        soil=site0.soil,
        causes=causes,
    )
    x_m, y_m = frame.cell_centers()
    y0, y1 = REPAIR_STRETCH_Y_M
    near = (y_m >= y0 - 1.0) & (y_m <= y1 + 1.0)
    # Where the soil was thrown: the machine may take it back (the band in front of the toe).
    spill = near & (x_m >= REPAIR_TOE_X_M - 2.0) & (x_m < REPAIR_TOE_X_M) & (part == Part.OUTSIDE)
    config = MissionConfig(
        stroke_mode="grade",
        work_zone=work_zone,
        dump_parts=(Part.FRONT_FACE,),
        reach_parts=(Part.FRONT_FACE,),
    )
    mission = Mission(
        site,
        desired,
        part,
        line,
        _policy_for(policy, line, **policy_options),
        seed,
        config=config,
        extra_work_mask=(part == Part.CREST) | spill,
    )
    eval_part = np.where(part > 0, Part.FRONT_FACE, Part.OUTSIDE).astype(np.uint8)
    result = ExperimentResult(
        "repair", policy, seed, mission, original, ground, eval_part=eval_part
    )
    stretch = (eval_part > 0) & (y_m >= y0) & (y_m <= y1) & (x_m >= REPAIR_TOE_X_M)
    result.revisions.append((0, f"corner built in {built.mission.cycles} cycles, torn down"))
    result.extra["built"] = _repair_errors(built.mission, eval_part > 0, stretch)
    result.extra["torn"] = _repair_errors(mission, eval_part > 0, stretch)
    result.extra["torn_bank_m3"] = torn.moved_bank_m3
    result.extra["build_machine_hours"] = built.mission.clock.hours()["total"]
    _loop(result, on_cycle, max_cycles=max_cycles)
    result.extra["repaired"] = _repair_errors(mission, eval_part > 0, stretch)
    result.wall_time_s = time.perf_counter() - start
    return result


def repair_passes(*, step_m: float = 0.5) -> list:
    """Shovel passes across the torn stretch: from the crest's back edge (3 m in from the
    toe) towards the toe, the load thrown 0.6 m in front of the toe."""
    from embank.fabrication.teardown import ShovelPass

    y0, y1 = REPAIR_STRETCH_Y_M
    x0 = REPAIR_TOE_X_M
    return [
        ShovelPass((x0 + 3.0, float(y)), (x0 + 0.2, float(y)), (x0 - 0.6, float(y)))
        for y in np.arange(y0 + 0.25, y1, step_m)
    ]


def _repair_errors(mission: Mission, whole: np.ndarray, stretch: np.ndarray) -> dict[str, float]:
    """Mean |normal error| of the torn stretch and of the whole design, on the true ground
    and on the machine's map."""
    truth = np.abs(mission.error_now_m())
    seen = np.abs(mission.error_map_now_m())
    return {
        "stretch_m": float(truth[stretch].mean()),
        "stretch_map_m": float(np.nanmean(seen[stretch])),
        "whole_m": float(truth[whole].mean()),
        "whole_map_m": float(np.nanmean(seen[whole])),
    }


RUNNERS: dict[str, Callable[..., ExperimentResult]] = {
    "s-curve": s_curve,
    "s-curve-symmetric": s_curve_symmetric,
    "corner": corner,
    "repair": repair,
}


def run_experiment(
    name: str, policy: str = "paper", seed: int = 0, **options: Any
) -> ExperimentResult:
    """Run one experiment by name (one of EXPERIMENTS)."""
    if name not in RUNNERS:
        raise ExperimentError(f"experiment must be one of {sorted(RUNNERS)}, got {name!r}")
    return RUNNERS[name](policy, seed, **options)
