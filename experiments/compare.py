"""The policy comparison: the same experiment, the same seeds, each policy; mean and
spread of machine hours and of the errors, on the machine's map and on the true ground,
per part of the line (issue 11, item 5). Policies are tuned on seeds 0-4; the comparison
reports the held-out seeds 10-19.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator, Mapping
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from multiprocessing import get_context
from typing import Any, TypedDict

import numpy as np

from embank.experiments.run import ExperimentError, run_experiment
from embank.fabrication.report import build_report

HELD_OUT_SEEDS = tuple(range(10, 20))
BASELINE = "paper"
TARGET_SAVING = 0.30  # the target: 30 % fewer machine hours


def verdict(
    hours: float, mean_m: float, p95_m: float, base: tuple[float, float, float]
) -> tuple[float, bool, bool, bool]:
    """(saving, mean_ok, p95_ok, met) of a policy's mean machine hours and map errors against
    the baseline's (hours, mean, p95): met is the target of >= 30 % fewer hours at an equal
    or lower mean and p95 error."""
    saving = 1.0 - hours / base[0]
    mean_ok, p95_ok = mean_m <= base[1], p95_m <= base[2]
    return saving, mean_ok, p95_ok, saving >= TARGET_SAVING and mean_ok and p95_ok


KEYS = (
    "machine_hours",
    "mean_error_map_m",
    "p95_abs_error_map_m",
    "mean_error_m",
    "p95_abs_error_m",
    "concave_map_m",
    "convex_map_m",
    "cycles",
    "driving_m",
    "wall_time_s",
)


class ComparisonRow(TypedDict):
    """One run's figures in the comparison (each of compare.json's ``runs``): its errors
    [m] on the true ground and on the machine's map, machine hours and effort."""

    policy: str
    seed: int
    mean_error_m: float
    p95_abs_error_m: float
    mean_error_map_m: float
    p95_abs_error_map_m: float
    concave_map_m: float
    convex_map_m: float
    concave_m: float
    convex_m: float
    machine_hours: float
    cycles: int
    driving_m: float
    cut_m3: float
    wall_time_s: float


@dataclass(frozen=True)
class PolicySummary:
    """A policy's figures over its runs: (mean, sample standard deviation) of each of KEYS
    that has a finite value, by name."""

    figures: Mapping[str, tuple[float, float]]
    runs: int


Report = Mapping[str, Any]  # a run's report.json (fabrication.report.build_report)


def row_of(report: Report) -> ComparisonRow:
    """The comparison's figures of one report.json."""
    by_line = report["mean_error_by_line_part_map_m"]
    return {
        "policy": str(report["policy"]),
        "seed": int(report["seed"]),
        "mean_error_m": report["mean_error_m"],
        "p95_abs_error_m": report["p95_abs_error_m"],
        "mean_error_map_m": report["mean_error_map_m"],
        "p95_abs_error_map_m": report["p95_abs_error_map_m"],
        "concave_map_m": by_line.get("concave", float("nan")),
        "convex_map_m": by_line.get("convex", float("nan")),
        "concave_m": report["mean_error_by_line_part_m"].get("concave", float("nan")),
        "convex_m": report["mean_error_by_line_part_m"].get("convex", float("nan")),
        "machine_hours": report["machine_hours"]["total"],
        "cycles": report["cycles"],
        "driving_m": report["driving_m"],
        "cut_m3": report["cut_m3"],
        "wall_time_s": report["wall_time_s"],
    }


Task = tuple[str, str, int, int | None, tuple[tuple[str, float], ...]]


def run_one(task: Task) -> dict[str, Any]:
    """One run, (experiment, policy, seed, max_cycles, policy options as (name, value)
    pairs) -> its report.json (a plain dict, so it crosses a process boundary)."""
    experiment, policy, seed, max_cycles, options = task
    return build_report(
        run_experiment(experiment, policy, seed, max_cycles=max_cycles, **dict(options))
    )


def run_reports(tasks: list[Task], *, jobs: int = 1) -> Iterator[dict[str, Any]]:
    """The report of each task in the tasks' order: with jobs > 1 the runs go to that many
    worker processes, and the reports still come back in this order."""
    if jobs <= 1:
        yield from map(run_one, tasks)
        return
    with ProcessPoolExecutor(max_workers=jobs, mp_context=get_context("spawn")) as pool:
        yield from pool.map(run_one, tasks)


def compare_reports(
    experiment: str,
    policies: Iterable[str],
    seeds: Iterable[int],
    *,
    jobs: int = 1,
    max_cycles: int | None = None,
) -> Iterator[dict[str, Any]]:
    """The report of each (policy, seed), policy by policy and seed by seed: with jobs > 1
    the runs go to that many worker processes, and the reports still come back in this
    order, so the table is the serial run's."""
    tasks: list[Task] = [(experiment, p, int(s), max_cycles, ()) for p in policies for s in seeds]
    return run_reports(tasks, jobs=jobs)


def progress_line(row: ComparisonRow) -> str:
    """The line printed per run as the comparison goes."""
    return (
        f"  {row['policy']:9s} seed {row['seed']}: {row['machine_hours']:.2f} h, error on the "
        f"map {row['mean_error_map_m']:.4f} m (p95 {row['p95_abs_error_map_m']:.3f}), "
        f"true {row['mean_error_m']:.4f} m, {row['cycles']} cycles, "
        f"{row['wall_time_s']:.1f} s"
    )


def compare_policies(
    experiment: str,
    policies: Iterable[str],
    seeds: Iterable[int],
    *,
    progress: bool = False,
    max_cycles: int | None = None,
    jobs: int = 1,
    on_report: Callable[[dict[str, Any]], object] | None = None,
) -> list[ComparisonRow]:
    """One row per (policy, seed), in that order whatever ``jobs`` is; ``on_report`` gets
    each run's full report as it arrives (in the same order)."""
    rows = []
    for report in compare_reports(experiment, policies, seeds, jobs=jobs, max_cycles=max_cycles):
        rows.append(row_of(report))
        if on_report is not None:
            on_report(report)
        if progress:
            print(progress_line(rows[-1]), flush=True)
    return rows


def gathered_rows(reports: Iterable[Report], policies: Iterable[str]) -> list[ComparisonRow]:
    """The rows of reports made apart (split seed ranges, single runs) in the order a
    comparison makes them: policy by policy (in ``policies``' order), seed by seed. A run
    given twice is kept once when its figures agree (a seed fixes a run; wall time aside)
    and refused when they do not."""
    order = {p: i for i, p in enumerate(policies)}
    kept: dict[tuple[str, int], ComparisonRow] = {}
    for report in reports:
        row = row_of(report)
        if row["policy"] not in order:
            raise ExperimentError(f"policy {row['policy']!r} is not one of {', '.join(order)}")
        key = (row["policy"], row["seed"])
        if key in kept and _figures(kept[key]) != _figures(row):
            raise ExperimentError(f"{key[0]} seed {key[1]} is given twice with other figures")
        kept.setdefault(key, row)
    return [kept[k] for k in sorted(kept, key=lambda k: (order[k[0]], k[1]))]


def _figures(row: ComparisonRow) -> str:
    return repr(sorted((k, v) for k, v in row.items() if k != "wall_time_s"))


def summary(rows: list[ComparisonRow]) -> dict[str, PolicySummary]:
    """Per policy: mean and sample standard deviation of each figure (NaN-free ones)."""
    out = {}
    for policy in dict.fromkeys(r["policy"] for r in rows):
        sel: list[Mapping[str, Any]] = [r for r in rows if r["policy"] == policy]
        figures = {}
        for key in KEYS:
            values = np.array([r.get(key, np.nan) for r in sel], dtype=np.float64)
            values = values[np.isfinite(values)]
            if values.size:
                spread = float(np.std(values, ddof=1)) if values.size > 1 else 0.0
                figures[key] = (float(values.mean()), spread)
        out[policy] = PolicySummary(figures, len(sel))
    return out


def _cell(st: PolicySummary, key: str, fmt: str) -> str:
    if key not in st.figures:
        return "n/a"
    mean, spread = st.figures[key]
    return f"{mean:{fmt}} ± {spread:{fmt}}"


def table_markdown(rows: list[ComparisonRow], *, experiment: str, command: str) -> str:
    """A Markdown table (mean ± standard deviation over the seeds) and the verdict against
    the baseline: hours saved, and whether the mean and p95 errors are equal or lower."""
    stats = summary(rows)
    seeds = sorted({r["seed"] for r in rows})
    lines = [
        f"Policy comparison on `{experiment}`, seeds {seeds[0]}-{seeds[-1]} "
        f"({len(seeds)} seeds each), made by `{command}`:",
        "",
        "| policy | machine hours | mean error, map [m] | p95, map [m] | mean error, true "
        "ground [m] | p95, true ground [m] | concave, map [m] | convex, map [m] | cycles "
        "| driving [m] | wall time [s] |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for policy, st in stats.items():
        cells = [
            _cell(st, "machine_hours", ".2f"),
            _cell(st, "mean_error_map_m", ".4f"),
            _cell(st, "p95_abs_error_map_m", ".4f"),
            _cell(st, "mean_error_m", ".4f"),
            _cell(st, "p95_abs_error_m", ".4f"),
            _cell(st, "concave_map_m", ".4f"),
            _cell(st, "convex_map_m", ".4f"),
            _cell(st, "cycles", ".0f"),
            _cell(st, "driving_m", ".0f"),
            _cell(st, "wall_time_s", ".1f"),
        ]
        lines.append(f"| {policy} | " + " | ".join(cells) + " |")
    if BASELINE in stats and len(stats) > 1:
        base = _verdict_figures(stats[BASELINE])
        for policy, st in stats.items():
            if policy == BASELINE:
                continue
            hours, mean_m, p95_m = _verdict_figures(st)
            saved, mean_ok, p95_ok, met = verdict(hours, mean_m, p95_m, base)
            lines += [
                "",
                f"`{policy}` uses {saved:.0%} fewer machine hours than `{BASELINE}`; on the "
                f"machine's map its mean error is {mean_m:.4f} m against "
                f"{base[1]:.4f} m ({'equal or lower' if mean_ok else 'higher'}"
                f") and its p95 {p95_m:.4f} m against "
                f"{base[2]:.4f} m ({'equal or lower' if p95_ok else 'higher'}"
                f"). Target (>= 30 % fewer hours at an equal or lower mean and p95): "
                f"{'met' if met else 'not met'}.",
            ]
    return "\n".join(lines)


def _verdict_figures(st: PolicySummary) -> tuple[float, float, float]:
    """The mean machine hours and the map's mean and p95 error, as verdict takes them."""
    figures = st.figures
    return (
        figures["machine_hours"][0],
        figures["mean_error_map_m"][0],
        figures["p95_abs_error_map_m"][0],
    )
