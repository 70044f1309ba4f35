"""report.json of an experiment: errors along the desired surface's normal (paper Sect. 4)
on the true ground and on the machine's own map, over the parts the machine reaches, per
part and per part of the line (concave, convex); volumes, cycles, machine hours, driving."""

from __future__ import annotations

import dataclasses
import json
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from embank.fabrication.line_parts import LinePart, line_part_labels, side_of_line
from embank.terrain.metrics import normal_error_m
from embank.terrain.parts import Part


def evaluation_parts(result: Any) -> np.ndarray:
    part = result.eval_part if result.eval_part is not None else result.mission.part
    return np.asarray(part, dtype=np.uint8)


def measured_mask(result: Any) -> np.ndarray:
    """The cells the errors are measured on: the parts the machine reaches from its path
    (reach.py; crest where in reach, back face out), or for a sequence of plans every
    plan's cells of the reachable parts."""
    mission = result.mission
    if result.eval_part is None:
        return np.asarray(mission.reach_mask, dtype=bool)
    return np.isin(evaluation_parts(result), mission.config.reach_parts) & (
        mission.desired.valid_mask
    )


def final_errors_m(result: Any) -> np.ndarray:
    """Signed normal error of the true final ground against the final desired map."""
    mission = result.mission
    return normal_error_m(mission.site.ground_map(), mission.desired)


def final_map_errors_m(result: Any) -> np.ndarray:
    """Signed normal error of the machine's own final map (NaN where it has no value)."""
    mission = result.mission
    return normal_error_m(mission.observed_map(), mission.desired)


def line_parts(result: Any) -> np.ndarray:
    """LinePart per measured cell: concave or convex as the machine sees the line."""
    mission = result.mission
    line = mission.design_line_xy
    side = side_of_line(line, tuple(mission.path.xy_m[len(mission.path.xy_m) // 2]))
    return line_part_labels(mission.site.frame, line, side, measured_mask(result))


def error_summary(
    err_m: np.ndarray, mask: np.ndarray, part: np.ndarray, line_part: np.ndarray
) -> dict:
    """Mean, p95 and signed mean of |err| over the mask's known cells, per part and per part
    of the line; parts without a known cell are left out."""
    known = mask & np.isfinite(err_m)
    a = np.abs(err_m)
    out: dict = {
        "mean_m": float(a[known].mean()),
        "p95_m": float(np.percentile(a[known], 95.0)),
        "mean_signed_m": float(err_m[known].mean()),
        "cells": int(known.sum()),
        "by_part_m": {},
        "by_line_part_m": {},
    }
    for p in Part:
        cells = known & (part == p)
        if p is not Part.OUTSIDE and cells.any():
            out["by_part_m"][p.key] = float(a[cells].mean())
    for lp in LinePart:
        cells = known & (line_part == lp)
        if cells.any():
            out["by_line_part_m"][lp.key] = {
                "mean_m": float(a[cells].mean()),
                "p95_m": float(np.percentile(a[cells], 95.0)),
                "mean_signed_m": float(err_m[cells].mean()),
                "by_part_m": {
                    p.key: float(a[cells & (part == p)].mean())
                    for p in Part
                    if p is not Part.OUTSIDE and (cells & (part == p)).any()
                },
            }
    return out


# The plan cuts (fills) a cell where the start ground lies this far above (below) the design.
SIGN_PLAN_TOLERANCE_M = 0.01


def sign_pattern(
    err_m: np.ndarray, plan_m: np.ndarray, mask: np.ndarray, *, tol_m: float = SIGN_PLAN_TOLERANCE_M
) -> dict:
    """Fig. 16's pattern: the share of cut cells left with positive error and of fill cells
    left with negative error.

    err_m : signed final error; plan_m : start ground - desired (> tol_m: the plan cuts
    there, < -tol_m: it fills); mask : the measured cells. NaN errors are left out.
    """
    known = mask & np.isfinite(err_m) & np.isfinite(plan_m)
    cut, fill = known & (plan_m > tol_m), known & (plan_m < -tol_m)
    return {
        "cut_cells": int(cut.sum()),
        "cut_positive_share": float((err_m[cut] > 0).mean()) if cut.any() else float("nan"),
        "fill_cells": int(fill.sum()),
        "fill_negative_share": float((err_m[fill] < 0).mean()) if fill.any() else float("nan"),
        "cut_mean_signed_m": float(err_m[cut].mean()) if cut.any() else float("nan"),
        "fill_mean_signed_m": float(err_m[fill].mean()) if fill.any() else float("nan"),
    }


def sign_patterns(result: Any) -> dict:
    """sign_pattern on the true ground and on the machine's map, against the start ground."""
    mission = result.mission
    plan = result.start_ground.z_m.astype(np.float64) - mission.desired.z_m.astype(np.float64)
    mask = measured_mask(result)
    return {
        "true_ground": sign_pattern(final_errors_m(result), plan, mask),
        "machine_map": sign_pattern(final_map_errors_m(result), plan, mask),
        "plan_tolerance_m": SIGN_PLAN_TOLERANCE_M,
    }


def policy_parameters(policy: Any) -> dict:
    """The policy's parameters by name (its dataclass fields), as the run used them."""
    if not dataclasses.is_dataclass(policy) or isinstance(policy, type):
        return {}
    return {f.name: getattr(policy, f.name) for f in dataclasses.fields(policy)}


def build_report(result: Any) -> dict:
    """The JSON-ready report of an ExperimentResult."""
    mission, site = result.mission, result.mission.site
    part = evaluation_parts(result)
    mask = measured_mask(result)
    lparts = line_parts(result)
    truth = error_summary(final_errors_m(result), mask, part, lparts)
    seen = error_summary(final_map_errors_m(result), mask, part, lparts)
    # Every part's error on the true ground, the unmeasured back face included (informative).
    err = final_errors_m(result)
    all_parts = {
        p.key: float(np.abs(err[part == p]).mean())
        for p in Part
        if p is not Part.OUTSIDE and (part == p).any()
    }
    led = site.ledger
    progress = mission.progress
    return {
        "experiment": result.name,
        "policy": result.policy,
        "policy_parameters": policy_parameters(mission.policy),
        "seed": result.seed,
        "work_zone": mission.config.work_zone,
        "placed_by_dump_part_m3": dict(mission.placed_by_part_m3),
        "mean_error_m": truth["mean_m"],
        "p95_abs_error_m": truth["p95_m"],
        "mean_error_map_m": seen["mean_m"],
        "p95_abs_error_map_m": seen["p95_m"],
        "mean_error_by_part_m": truth["by_part_m"],
        "mean_error_by_line_part_m": {k: v["mean_m"] for k, v in truth["by_line_part_m"].items()},
        "mean_error_by_line_part_map_m": {
            k: v["mean_m"] for k, v in seen["by_line_part_m"].items()
        },
        "mean_error_every_part_m": all_parts,
        "mean_signed_error_m": truth["mean_signed_m"],
        "error_cells": truth["cells"],
        "errors": {"true_ground": truth, "machine_map": seen},
        "sign_pattern": sign_patterns(result),
        "error_causes": "earlier model" if site.causes is None else site.causes.label(),
        "cut_m3": float(led.cut_bank_m3),
        "fill_m3": float(led.fill_placed_m3),
        "lost_m3": float(led.lost_bank_m3),
        "spoil_bank_m3": float(led.spoil_bank_m3),
        "delivered_m3": float(led.delivered_m3),
        "volume_convention": "cut and lost in bank m3; fill placed m3 = swell x bank",
        "swell_factor": site.soil.swell_factor,
        "soil": {
            "type": site.soil.soil.key,
            "repose_deg": site.soil.repose_deg,
            "source": site.soil.soil.source,
        },
        "cycles": int(mission.cycles),
        "strokes": int(led.strokes),
        "dumps": int(led.dumps),
        "machine_hours": dict(progress.machine_hours),
        "driving_m": float(mission.driving_m),
        "revisions": [{"cycle": c, "message": m} for c, m in result.revisions],
        "extra": dict(result.extra),
        "wall_time_s": float(result.wall_time_s),
        "error_measure": (
            "abs error along the desired surface normal over the parts the machine reaches "
            "from its driving path (swale, front face, crest in reach; back face out); "
            "mean_error_m on the simulator's true ground, mean_error_map_m on the machine's "
            "own map (as the paper measured)"
        ),
    }


def write_json_atomic(data: dict, path: str | os.PathLike) -> Path:
    """Write JSON to a temp file beside ``path`` and rename it into place."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as fh:
            json.dump(data, fh, indent=2)
            fh.write("\n")
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path
