"""Each error cause's share of the final error (issue 31.2): the S-curve run with every
cause on, with each switched off in turn, with none, and with the earlier model.

    .venv/bin/python -m embank.experiments.causes [--first-seed 10] [--seeds 10] -o OUT

Writes OUT/runs/<setting>-seedN.json (the run's report.json; a run already there is read,
not repeated) and OUT/causes.md, the table. A cause's share is the error it adds over the
others, E(all) - E(all but it), over the sum of those differences; alone ("+cause"
settings), E(it alone) - E(none) over their sum; E(none) is what no cause makes (the
straight edge's fit, the stand, the grid).
"""

from __future__ import annotations

import argparse
import json
import statistics
from collections.abc import Callable
from pathlib import Path
from typing import Any

from embank.fabrication.causes import CAUSES, ErrorCauses

SETTINGS: dict[str, ErrorCauses | None] = {
    "all": ErrorCauses(),
    **{f"-{c}": ErrorCauses().without(c) for c in CAUSES},
    "none": ErrorCauses.none(),
    **{f"+{c}": ErrorCauses().only(c) for c in CAUSES},
    "earlier": None,
}


def run_setting(name: str, seed: int, *, experiment: str = "s-curve", policy: str = "paper"):
    """report.json of one run of the experiment under the named setting."""
    from embank.experiments.run import run_experiment
    from embank.fabrication.report import build_report

    result = run_experiment(experiment, policy, seed, causes=SETTINGS[name])
    return build_report(result)


def cached_report(path: Path, make: Callable[[], dict[str, Any]]) -> dict[str, Any]:
    """The report.json at path, or make() written there first (a run is never repeated)."""
    from embank.fabrication.report import write_json_atomic

    if path.exists():
        report: dict[str, Any] = json.loads(path.read_text())
        return report
    report = make()
    write_json_atomic(report, path)
    return report


def _figures(report: dict[str, Any]) -> dict[str, float]:
    sign = report["sign_pattern"]["true_ground"]
    return {
        "mean": report["mean_error_m"],
        "map": report["mean_error_map_m"],
        "p95": report["p95_abs_error_m"],
        "hours": report["machine_hours"]["total"],
        "cut_pos": sign["cut_positive_share"],
        "fill_neg": sign["fill_negative_share"],
    }


def table_markdown(rows: dict[str, list[dict[str, float]]], *, command: str) -> str:
    """The table: per setting the mean over seeds of each figure, and each cause's share."""
    mean = {k: {f: statistics.fmean(r[f] for r in v) for f in v[0]} for k, v in rows.items()}
    # what a cause adds: over the others (all - all but it), and alone (it alone - none),
    # with the standard error of the paired (same seed) differences
    adds, spread, totals = {}, {}, {}
    for sign, base, sub in (("-", "all", True), ("+", "none", False)):
        named = [n for n in rows if n.startswith(sign) and base in rows]
        for name in named:
            pairs = zip(rows[base], rows[name], strict=True)
            diffs = [(a["mean"] - b["mean"]) if sub else (b["mean"] - a["mean"]) for a, b in pairs]
            adds[name] = statistics.fmean(diffs)
            spread[name] = (
                statistics.stdev(diffs) / len(diffs) ** 0.5 if len(diffs) > 1 else float("nan")
            )
        totals[sign] = sum(max(adds[n], 0.0) for n in named)
    seeds = len(rows["all"])
    lines = [
        f"S-curve, paper policy, {seeds} seeds; `{command}`",
        "",
        "| setting | mean error, true ground [m] | on the map [m] | p95 [m] | machine hours "
        "| cut cells > 0 | fill cells < 0 | error it adds (± s.e.) [m] | share |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, m in mean.items():
        if len(rows[name]) != seeds:
            raise ValueError(f"setting {name} has {len(rows[name])} runs, 'all' has {seeds}")
        add = share = ""
        if name in adds:
            total = totals[name[0]]
            add = f"{adds[name]:+.4f} ± {spread[name]:.4f}"
            share = f"{max(adds[name], 0.0) / total:.0%}" if total > 0 else "-"
        label = {"-": "all but ", "+": "only "}.get(name[0], "") + name.lstrip("+-")
        lines.append(
            f"| {label} | {m['mean']:.4f} | {m['map']:.4f} | {m['p95']:.3f} | {m['hours']:.2f} "
            f"| {m['cut_pos']:.0%} | {m['fill_neg']:.0%} | {add} | {share} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--first-seed", type=int, default=10)
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--settings", default=",".join(SETTINGS))
    parser.add_argument("-o", "--out", required=True)
    args = parser.parse_args(argv)
    names = args.settings.split(",")
    unknown = [n for n in names if n not in SETTINGS]
    if unknown or "all" not in names:
        parser.error(f"--settings: need 'all', one of {', '.join(SETTINGS)}; got {unknown}")
    runs = Path(args.out) / "runs"
    rows: dict[str, list[dict[str, float]]] = {}
    for seed in range(args.first_seed, args.first_seed + args.seeds):
        for name in names:
            path = runs / f"{name}-seed{seed}.json"
            report = cached_report(path, lambda: run_setting(name, seed))  # noqa: B023
            rows.setdefault(name, []).append(_figures(report))
            print(f"{name} seed {seed}: {_figures(report)}", flush=True)
    command = (
        f"python -m embank.experiments.causes --first-seed {args.first_seed} "
        f"--seeds {args.seeds} -o OUT"
    )
    text = table_markdown(rows, command=command)
    (Path(args.out) / "causes.md").write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
