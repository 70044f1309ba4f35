"""`embank simulate`: the paper's experiments in the excavator simulator, and the policy
comparison over seeds.

    embank simulate s-curve|s-curve-symmetric|corner|repair [--policy paper|lookahead] [--seed N]
        [--work-zone paper|dump-reach] -o OUTDIR
    embank simulate compare [--compare-experiment s-curve] [--first-seed 10] [--seeds 10] [--jobs N] [-o OUTDIR]
    embank simulate tradeoff --setting NAME=VALUE[,NAME=VALUE] ... [--first-seed 0] [--seeds 5] [-o OUTDIR]

The comparison's default seeds are the held-out 10-19: the policies were tuned on 0-4.
The trade-off (hours against error over settings of `lookahead`) runs on the tuning seeds
0-4 by default.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from embank.experiments.compare import ComparisonRow
    from embank.experiments.tradeoff import TradeoffRow

EXPERIMENTS = ("s-curve", "s-curve-symmetric", "corner", "repair")
POLICIES = ("paper", "lookahead")
WORK_ZONES = ("paper", "dump-reach")  # fabrication.reach.WORK_ZONES


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = subparsers.add_parser(
        "simulate",
        help="run an experiment in the excavator simulator",
        description=__doc__.splitlines()[0],
    )
    parser.add_argument(
        "experiment",
        choices=(*EXPERIMENTS, "compare", "tradeoff"),
        help="the experiment, 'compare' for the policy table over seeds, or 'tradeoff' for "
        "hours against error over settings of a policy",
    )
    parser.add_argument(
        "--policy",
        default=None,
        help="planning policy: paper or lookahead (default paper; tradeoff: lookahead)",
    )
    parser.add_argument("--seed", type=int, default=0, help="random seed of the run")
    parser.add_argument("-o", "--out", help="output folder (report.json and PNGs)")
    parser.add_argument("--max-cycles", type=int, default=None, help="stop after this many cycles")
    parser.add_argument(
        "--seeds", type=int, default=10, help="compare: how many seeds (default 10)"
    )
    parser.add_argument(
        "--first-seed",
        type=int,
        default=None,
        help="compare: the first seed (default 10: the held-out seeds 10-19; tuning used 0-4); "
        "tradeoff: default 0 (the tuning seeds)",
    )
    parser.add_argument(
        "--setting",
        action="append",
        default=None,
        metavar="NAME=VALUE[,NAME=VALUE]",
        help="tradeoff: one setting of the policy (--policy, default lookahead) per option; "
        "an empty string is its defaults",
    )
    parser.add_argument(
        "--compare-experiment",
        "--experiment-name",
        dest="compare_experiment",
        default="s-curve",
        choices=EXPERIMENTS,
        help="compare: which experiment",
    )
    parser.add_argument(
        "--jobs",
        type=int,
        default=1,
        help="compare: worker processes running the seeds in parallel (default 1); the table "
        "is the serial run's",
    )
    parser.add_argument(
        "--from-runs",
        nargs="+",
        metavar="PATH",
        help="compare: no runs, the table of these report.json files (or folders of them: "
        "a comparison's runs/, single runs' -o folders), in the comparison's order",
    )
    parser.add_argument(
        "--work-zone",
        default="paper",
        help="where the machine dumps: paper (default; Sect. 3: only the cells it digs and "
        "measures, within its reach of the driving path) or dump-reach (the earlier zone: "
        "the back face too, out to the dump reach; for comparison)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.set_defaults(func=run)


def _check(args) -> None:
    from embank.cli import UsageError

    if args.policy is None:
        args.policy = "lookahead" if args.experiment == "tradeoff" else "paper"
    if args.first_seed is None:
        args.first_seed = 0 if args.experiment == "tradeoff" else 10
    if args.policy not in POLICIES:
        raise UsageError(f"--policy must be one of {', '.join(POLICIES)}, got {args.policy!r}")
    if args.work_zone not in WORK_ZONES:
        raise UsageError(
            f"--work-zone must be one of {', '.join(WORK_ZONES)}, got {args.work_zone!r}"
        )
    if args.max_cycles is not None and args.max_cycles < 1:
        raise UsageError(f"--max-cycles must be >= 1, got {args.max_cycles}")
    if args.experiment == "tradeoff" and not args.from_runs:
        if not args.setting:
            raise UsageError("tradeoff needs at least one --setting NAME=VALUE[,NAME=VALUE]")
        if args.policy == "paper":
            raise UsageError("tradeoff: --policy is the policy set against 'paper', not 'paper'")
    if args.experiment in ("compare", "tradeoff"):
        if args.seeds < 1:
            raise UsageError(f"--seeds must be >= 1, got {args.seeds}")
        if args.first_seed < 0:
            raise UsageError(f"--first-seed must be >= 0, got {args.first_seed}")
        if args.jobs < 1:
            raise UsageError(f"--jobs must be >= 1, got {args.jobs}")
    elif args.jobs != 1:
        raise UsageError("--jobs is for 'compare': a single run is one process")
    elif not args.out:
        raise UsageError("-o OUTDIR is required: the folder for report.json and the PNGs")


def run(args: argparse.Namespace) -> int:
    _check(args)
    if args.experiment == "compare":
        return _compare(args)
    if args.experiment == "tradeoff":
        return _tradeoff(args)
    return _single(args)


def _progress_bar(disabled: bool, desc: str):
    from tqdm import tqdm

    return tqdm(desc=desc, unit="cycle", disable=disabled, dynamic_ncols=True)


def _on_cycle(bar):
    def update(mission, report) -> None:
        bar.update(1)
        bar.set_postfix(
            moved_m3=f"{mission.volume_moved_m3:.1f}",
            error_m=f"{report.mean_error_m:.3f}",
            refresh=False,
        )

    return update


def _single(args) -> int:
    import os
    import shutil
    import tempfile

    from embank.experiments.run import run_experiment
    from embank.fabrication.pictures import write_pictures
    from embank.fabrication.report import build_report, write_json_atomic

    out = Path(args.out)
    with _progress_bar(args.no_progress, f"{args.experiment} ({args.policy})") as bar:
        result = run_experiment(
            args.experiment,
            args.policy,
            args.seed,
            on_cycle=_on_cycle(bar),
            max_cycles=args.max_cycles,
            work_zone=args.work_zone,
        )
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}."))
    try:
        report = build_report(result)
        write_json_atomic(report, staging / "report.json")
        write_pictures(result, staging)
        out.mkdir(parents=True, exist_ok=True)
        for item in staging.iterdir():
            os.replace(item, out / item.name)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    hours = report["machine_hours"]["total"]
    by_line = ", ".join(
        f"{k} {v:.4f} m" for k, v in report["mean_error_by_line_part_map_m"].items()
    )
    print(
        f"{args.experiment} ({args.policy}, seed {args.seed}, work zone {args.work_zone}): mean error on the machine's map "
        f"{report['mean_error_map_m']:.4f} m (p95 {report['p95_abs_error_map_m']:.3f} m; "
        f"{by_line}), on the true ground {report['mean_error_m']:.4f} m "
        f"(p95 {report['p95_abs_error_m']:.3f} m), "
        f"{report['cycles']} cycles, {hours:.2f} machine hours, cut {report['cut_m3']:.1f} m3, "
        f"fill {report['fill_m3']:.1f} m3, lost {report['lost_m3']:.2f} m3 -> {out}"
    )
    print(_sign_line(report))
    return 0


def _sign_line(report: dict[str, Any]) -> str:
    """Fig. 16's sign pattern as one line: cut cells left high, fill cells left low."""
    truth, seen = (report["sign_pattern"][k] for k in ("true_ground", "machine_map"))
    return (
        f"sign pattern (Fig. 16; error causes {report['error_causes']}): "
        f"{truth['cut_positive_share']:.0%} of {truth['cut_cells']} cut cells above the design, "
        f"{truth['fill_negative_share']:.0%} of {truth['fill_cells']} fill cells below it on the "
        f"true ground ({seen['cut_positive_share']:.0%} and {seen['fill_negative_share']:.0%} "
        "on the machine's map)"
    )


def _compare(args) -> int:

    from embank.experiments.compare import compare_policies, table_markdown

    out = Path(args.out) if args.out else None
    if args.from_runs:
        return _gather(args, out)
    rows = compare_policies(
        args.compare_experiment,
        POLICIES,
        range(args.first_seed, args.first_seed + args.seeds),
        progress=not args.no_progress,
        max_cycles=args.max_cycles,
        jobs=args.jobs,
        on_report=None if out is None else _keep_report(out / "runs"),
    )
    command = (
        f"embank simulate compare --compare-experiment {args.compare_experiment} "
        f"--first-seed {args.first_seed} --seeds {args.seeds}"
    )
    text = table_markdown(rows, experiment=args.compare_experiment, command=command)
    print(text)
    _write_table(out, command, rows, text)
    return 0


def _keep_report(folder: Path, *, tagged: bool = False) -> Callable[[dict[str, Any]], None]:
    """Writes each run's report.json as ``POLICY-seedN.json`` under the folder; ``tagged``
    puts the report's ``setting`` in the name too (``POLICY-SETTING-seedN.json``)."""
    import re

    from embank.fabrication.report import write_json_atomic

    folder.mkdir(parents=True, exist_ok=True)

    def keep(report: dict[str, Any]) -> None:
        tag = ""
        if tagged and report.get("setting") not in (None, report["policy"]):
            tag = "-" + re.sub(r"[^A-Za-z0-9.-]+", "_", str(report["setting"])).strip("_")
        write_json_atomic(report, folder / f"{report['policy']}{tag}-seed{report['seed']}.json")

    return keep


def _read_reports(paths: list[str]) -> list[dict[str, Any]]:
    """The report.json files named, or every ``*.json`` in a folder named."""
    import json

    from embank.cli import UsageError

    files = []
    for name in paths:
        path = Path(name)
        if path.is_dir():
            found = sorted(path.glob("*.json"))
            if not found:
                raise UsageError(f"--from-runs: no report .json in {path}")
            files += found
        elif path.is_file():
            files.append(path)
        else:
            raise UsageError(f"--from-runs: no such file or folder: {path}")
    reports = []
    for path in files:
        try:
            report = json.loads(path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise UsageError(f"--from-runs: {path} is not readable JSON ({exc})") from exc
        if not isinstance(report, dict) or not {"policy", "seed", "experiment"} <= report.keys():
            raise UsageError(f"--from-runs: {path} is not a simulator report.json")
        reports.append(report)
    return reports


def _gather(args: argparse.Namespace, out: Path | None) -> int:
    """The comparison's table of runs made apart, by the comparison's own code."""
    from embank.cli import UsageError
    from embank.experiments.compare import gathered_rows, table_markdown
    from embank.experiments.run import ExperimentError

    reports = _read_reports(args.from_runs)
    experiments = sorted({r["experiment"] for r in reports})
    if len(experiments) != 1:
        raise UsageError(f"--from-runs: the reports are of {', '.join(experiments)}, not one")
    try:
        rows = gathered_rows(reports, POLICIES)
    except (ExperimentError, KeyError, TypeError, ValueError) as exc:
        raise UsageError(f"--from-runs: {exc}") from exc
    seeds = sorted({r["seed"] for r in rows})
    complete = len(rows) == len(POLICIES) * len(seeds) and seeds == list(
        range(seeds[0], seeds[0] + len(seeds))
    )
    command = f"embank simulate compare --compare-experiment {experiments[0]} " + (
        f"--first-seed {seeds[0]} --seeds {len(seeds)}"
        if complete
        else "--from-runs ... (not every policy on every seed)"
    )
    text = table_markdown(rows, experiment=experiments[0], command=command)
    print(text)
    _write_table(out, command, rows, text)
    return 0


def _write_table(out: Path | None, command: str, rows: list[ComparisonRow], text: str) -> None:
    """compare.json (the command and the rows) and compare.md (the table) under ``out``."""
    from embank.fabrication.report import write_json_atomic

    if out is None:
        return
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic({"command": command, "runs": rows}, out / "compare.json")
    (out / "compare.md").write_text(text + "\n")


def _tradeoff(args) -> int:
    """Hours against error over the settings, the baseline on the same seeds."""

    from embank.cli import UsageError
    from embank.experiments.compare import progress_line
    from embank.experiments.run import ExperimentError
    from embank.experiments.tradeoff import parse_setting, tradeoff_rows

    if args.from_runs:
        return _gather_tradeoff(args)
    try:
        settings = [parse_setting(text) for text in args.setting]
    except ExperimentError as exc:
        raise UsageError(f"--setting: {exc}") from exc
    _check_setting_names(args.policy, settings)
    out = Path(args.out) if args.out else None
    keep = None if out is None else _keep_report(out / "runs", tagged=True)

    def on_row(row: TradeoffRow, report: dict[str, Any]) -> None:
        if keep is not None:
            keep({**report, "setting": row["setting"]})
        if not args.no_progress:
            print(f"  [{row['setting']}]" + progress_line(row), flush=True)

    rows = tradeoff_rows(
        args.compare_experiment,
        args.policy,
        settings,
        range(args.first_seed, args.first_seed + args.seeds),
        jobs=args.jobs,
        max_cycles=args.max_cycles,
        on_row=on_row,
    )
    setting_args = " ".join(f"--setting '{text}'" for text in args.setting)
    command = (
        f"embank simulate tradeoff --compare-experiment {args.compare_experiment} --policy "
        f"{args.policy} {setting_args} --first-seed {args.first_seed} --seeds {args.seeds}"
    )
    _write_tradeoff(out, command, rows, args.compare_experiment, args.policy)
    return 0


def _gather_tradeoff(args) -> int:
    """The trade-off's table of runs made apart, by the trade-off's own code."""

    from embank.cli import UsageError
    from embank.experiments.run import ExperimentError
    from embank.experiments.tradeoff import gathered_tradeoff_rows

    reports = _read_reports(args.from_runs)
    experiments = sorted({r["experiment"] for r in reports})
    if len(experiments) != 1:
        raise UsageError(f"--from-runs: the reports are of {', '.join(experiments)}, not one")
    try:
        rows = gathered_tradeoff_rows(reports)
    except (ExperimentError, KeyError, TypeError, ValueError) as exc:
        raise UsageError(f"--from-runs: {exc}") from exc
    policies = sorted({r["policy"] for r in rows} - {"paper"}) or ["paper"]
    seeds = sorted({r["seed"] for r in rows})
    command = (
        f"embank simulate tradeoff --from-runs ... (seeds {', '.join(map(str, seeds))}: the "
        "seeds every setting has)"
    )
    out = Path(args.out) if args.out else None
    _write_tradeoff(out, command, rows, experiments[0], ", ".join(policies))
    return 0


def _write_tradeoff(
    out: Path | None, command: str, rows: list[TradeoffRow], experiment: str, policy: str
) -> None:
    """Prints the trade-off's table; with ``out`` also tradeoff.json, .md and .png there."""
    from embank.experiments.tradeoff import tradeoff_markdown, tradeoff_png
    from embank.fabrication.report import write_json_atomic

    text = tradeoff_markdown(rows, experiment=experiment, policy=policy, command=command)
    print(text)
    if out is None:
        return
    write_json_atomic({"command": command, "runs": rows}, out / "tradeoff.json")
    (out / "tradeoff.md").write_text(text + "\n")
    tradeoff_png(rows, out / "tradeoff.png", experiment=experiment, policy=policy)


def _check_setting_names(policy: str, settings) -> None:
    """Every setting names fields of the policy (a typo is a usage error, not a crash)."""
    import dataclasses

    from embank.cli import UsageError
    from embank.fabrication.policies import POLICIES as CLASSES

    fields = {f.name for f in dataclasses.fields(CLASSES[policy])} - {"name"}
    for setting in settings:
        for name, _ in setting:
            if name not in fields:
                raise UsageError(
                    f"--setting: {policy} has no parameter {name!r} (one of "
                    f"{', '.join(sorted(fields))})"
                )
