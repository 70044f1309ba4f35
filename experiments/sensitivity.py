"""Sensitivity of the S-curve's figures to the parameters the paper does not publish
(issue 31.3): each parameter at a low and a high value, the rest at their defaults, and a
band per paper figure, the range of the settings' means.

    .venv/bin/python -m embank.experiments.sensitivity [--first-seed 0] [--seeds 2] -o OUT

The tuning seeds (0-4) by default: this is the calibration table. Writes
OUT/runs/<setting>-seedN.json (a run already there is read, not repeated) and
OUT/sensitivity.md. The corner's figure (0.032 m) needs the corner's runs and is not part
of it.
"""

from __future__ import annotations

import argparse
import statistics
from dataclasses import replace
from pathlib import Path
from typing import Any

from embank.experiments.causes import cached_report
from embank.fabrication.causes import CauseParams, ErrorCauses
from embank.fabrication.machine import MachineSpec
from embank.fabrication.soil import SoilParams
from embank.terrain.soils import soil_type

# name -> (low, high); the value a run's setting is named by
PARAMETERS: dict[str, tuple[float, float]] = {
    "theta_plus_m": (0.03, 0.07),  # paper policy, theta- = -theta+
    "alpha_deg": (5.0, 25.0),
    "loss_fraction": (0.0, 0.06),
    "repose_deg": (30.0, 40.0),
    "bucket_volume_m3": (0.35, 0.7),
    "tracking_joint_sigma_rad": (0.001, 0.004),
    "gnss_sigma_xy_m": (0.005, 0.02),  # vertical 1.5 x
    "lidar_beam_sigma_m": (0.015, 0.06),
    "cut_margin_share": (0.25, 1.0),
}
DEFAULTS = {
    "theta_plus_m": 0.05,
    "alpha_deg": 15.0,
    "loss_fraction": 0.03,
    "repose_deg": 35.0,
    "bucket_volume_m3": 0.5,
    "tracking_joint_sigma_rad": 0.002,
    "gnss_sigma_xy_m": 0.01,
    "lidar_beam_sigma_m": 0.03,
    "cut_margin_share": 0.5,
}
# The paper's figures (Sect. 4.1) and the report field each is compared with.
PAPER = {"concave, map [m]": 0.038, "overall, map [m]": 0.056, "machine hours": 6.0}


def run_one(name: str, value: float | None, seed: int) -> dict[str, Any]:
    """report.json of the S-curve (paper policy) with one parameter set (None: defaults)."""
    from embank.experiments.run import run_experiment
    from embank.fabrication.report import build_report

    v = DEFAULTS.get(name, 0.0) if value is None else value
    policy: dict[str, float] = {}
    params = CauseParams()
    spec, soil = MachineSpec(), None
    if name in ("theta_plus_m", "alpha_deg"):
        policy[name] = v
    elif name in ("loss_fraction", "repose_deg"):
        clay = soil_type("clay")
        soil = SoilParams(
            loss_fraction=v if name == "loss_fraction" else 0.03,
            soil=replace(clay, repose_deg=v) if name == "repose_deg" else clay,
        )
    elif name == "bucket_volume_m3":
        spec = MachineSpec(bucket_volume_m3=v)
    elif name == "gnss_sigma_xy_m":
        params = replace(params, gnss_sigma_xy_m=v, gnss_sigma_z_m=1.5 * v)
    elif value is not None:
        params = replace(params, **{name: v})
    result = run_experiment(
        "s-curve",
        "paper",
        seed,
        causes=ErrorCauses(params=params),
        spec=spec,
        soil=soil,
        **policy,
    )
    return build_report(result)


def figures(report: dict[str, Any]) -> dict[str, float]:
    return {
        "concave, map [m]": report["mean_error_by_line_part_map_m"]["concave"],
        "overall, map [m]": report["mean_error_map_m"],
        "machine hours": report["machine_hours"]["total"],
        "cut cells > 0": report["sign_pattern"]["true_ground"]["cut_positive_share"],
    }


def table_markdown(rows: dict[str, list[dict[str, float]]], *, command: str) -> str:
    """Per setting the mean over seeds; then each paper figure's band and inside/outside."""
    mean = {k: {f: statistics.fmean(r[f] for r in v) for f in v[0]} for k, v in rows.items()}
    names = list(next(iter(mean.values())))
    lines = [
        f"S-curve, paper policy; `{command}`",
        "",
        "| setting | " + " | ".join(names) + " |",
        "|---|" + "---|" * len(names),
    ]
    for setting, m in mean.items():
        lines.append(f"| {setting} | " + " | ".join(f"{m[n]:.3f}" for n in names) + " |")
    lines += ["", "| paper figure | paper | band over the settings | inside |", "|---|---|---|---|"]
    for fig, value in PAPER.items():
        lo = min(m[fig] for m in mean.values())
        hi = max(m[fig] for m in mean.values())
        inside = "yes" if lo <= value <= hi else "no"
        lines.append(f"| {fig} | {value} | {lo:.3f} - {hi:.3f} | {inside} |")
    lines.append("| corner [m] | 0.032 | not run | - |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--parameters", default=",".join(PARAMETERS))
    parser.add_argument("-o", "--out", required=True)
    args = parser.parse_args(argv)
    chosen = args.parameters.split(",")
    unknown = [n for n in chosen if n not in PARAMETERS]
    if unknown:
        parser.error(f"--parameters: one of {', '.join(PARAMETERS)}; got {unknown}")
    settings: list[tuple[str, str, float | None]] = [("defaults", "defaults", None)]
    value: float | None
    for name in chosen:
        for value in PARAMETERS[name]:
            settings.append((f"{name}={value:g}", name, value))
    runs = Path(args.out) / "runs"
    rows: dict[str, list[dict[str, float]]] = {}
    for seed in range(args.first_seed, args.first_seed + args.seeds):
        for label, name, value in settings:
            path = runs / f"{label}-seed{seed}.json"
            report = cached_report(path, lambda: run_one(name, value, seed))  # noqa: B023
            rows.setdefault(label, []).append(figures(report))
            print(f"{label} seed {seed}: {figures(report)}", flush=True)
    command = (
        f"python -m embank.experiments.sensitivity --first-seed {args.first_seed} "
        f"--seeds {args.seeds} -o OUT"
    )
    text = table_markdown(rows, command=command)
    (Path(args.out) / "sensitivity.md").write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
