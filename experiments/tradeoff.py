"""The trade-off between machine hours and error over a policy's settings, on the tuning
seeds (0-4): where the improved policy does not meet the 30 % target, what another
setting buys and what it costs (issue 11, item 5). The baseline runs once per seed, each
setting of the policy on the same seeds.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from embank.experiments.compare import (
    BASELINE,
    TARGET_SAVING,
    ComparisonRow,
    Report,
    Task,
    row_of,
    run_reports,
    verdict,
)
from embank.experiments.run import ExperimentError

TUNING_SEEDS = tuple(range(0, 5))

Setting = tuple[tuple[str, float], ...]


class TradeoffRow(ComparisonRow):
    """One run of the trade-off (each of tradeoff.json's ``runs``): the comparison's
    figures and the label of its setting (the baseline's is its name)."""

    setting: str


@dataclass(frozen=True)
class SettingSummary:
    """One setting over its seeds: the hours' mean and sample spread, the mean of the map's
    mean and p95 error [m] and of the cycles; the saving of hours against the baseline and
    whether the target is met (the baseline's own: 0.0 and False)."""

    setting: str
    runs: int
    hours_mean: float
    hours_sd: float
    mean_map_m: float
    p95_map_m: float
    cycles: float
    saving: float
    met: bool


def parse_setting(text: str) -> Setting:
    """``"theta_plus_m=0.05,theta_minus_m=-0.03"`` -> (("theta_plus_m", 0.05), ...);
    an empty text is the policy's defaults."""
    pairs = []
    for item in filter(None, (part.strip() for part in text.split(","))):
        name, sep, value = item.partition("=")
        if not sep or not name.strip():
            raise ExperimentError(f"a setting is NAME=VALUE[,NAME=VALUE], got {item!r}")
        try:
            pairs.append((name.strip(), float(value)))
        except ValueError:
            raise ExperimentError(f"setting {name.strip()!r}: {value!r} is not a number") from None
    return tuple(pairs)


def setting_label(setting: Setting) -> str:
    return ", ".join(f"{k}={v:g}" for k, v in setting) or "defaults"


def tradeoff_rows(
    experiment: str,
    policy: str,
    settings: Sequence[Setting],
    seeds: Iterable[int],
    *,
    jobs: int = 1,
    max_cycles: int | None = None,
    on_row: Callable[[TradeoffRow, dict[str, Any]], object] | None = None,
) -> list[TradeoffRow]:
    """One row per run: the baseline on every seed, then each setting of ``policy`` on
    every seed; a row's ``setting`` is its label (the baseline's is its name)."""
    seeds = [int(s) for s in seeds]
    tasks: list[Task] = [(experiment, BASELINE, s, max_cycles, ()) for s in seeds]
    tasks += [(experiment, policy, s, max_cycles, tuple(st)) for st in settings for s in seeds]
    labels = [BASELINE] * len(seeds) + [setting_label(st) for st in settings for _ in seeds]
    rows: list[TradeoffRow] = []
    for label, report in zip(labels, run_reports(tasks, jobs=jobs), strict=True):
        rows.append(TradeoffRow(**row_of(report), setting=label))
        if on_row is not None:
            on_row(rows[-1], report)
    return rows


def gathered_tradeoff_rows(reports: Iterable[Report]) -> list[TradeoffRow]:
    """The rows of runs made apart (a trade-off's runs/, single runs tagged with their
    ``setting``), in a trade-off's order: the baseline, then the settings by label, seed by
    seed, on the seeds every setting has (so each mean is over the same seeds)."""
    kept: dict[tuple[str, int], TradeoffRow] = {}
    for report in reports:
        label = report.get("setting", BASELINE if report["policy"] == BASELINE else None)
        if label is None:
            raise ExperimentError(
                f"{report['policy']} seed {report['seed']}: a run of the policy needs its "
                "'setting' (made by 'embank simulate tradeoff -o')"
            )
        kept.setdefault((label, int(report["seed"])), TradeoffRow(**row_of(report), setting=label))
    labels = sorted({k[0] for k in kept}, key=lambda label: (label != BASELINE, label))
    if BASELINE not in labels:
        raise ExperimentError(f"no run of the baseline {BASELINE!r} among the reports")
    seeds = set.intersection(*({s for lab, s in kept if lab == label} for label in labels))
    if not seeds:
        raise ExperimentError("no seed is run by every setting")
    return [kept[(label, s)] for label in labels for s in sorted(seeds)]


def tradeoff_summary(rows: list[TradeoffRow]) -> list[SettingSummary]:
    """Per setting, in the rows' order: mean and sample spread of the hours, mean of the
    map's mean and p95 error, the saving against the baseline and whether the target is met
    (>= 30 % fewer hours at an equal or lower mean and p95 on the map)."""
    labels = list(dict.fromkeys(r["setting"] for r in rows))
    if not labels or labels[0] != BASELINE:
        raise ExperimentError(f"the rows must start with the baseline {BASELINE!r}")
    figures = [_setting_figures([r for r in rows if r["setting"] == label]) for label in labels]
    base = figures[0]
    out = []
    for label, (runs, hours, mean_m, p95_m, cycles) in zip(labels, figures, strict=True):
        saving, _, _, met = verdict(
            float(hours.mean()), mean_m, p95_m, (float(base[1].mean()), base[2], base[3])
        )
        out.append(
            SettingSummary(
                setting=label,
                runs=runs,
                hours_mean=float(hours.mean()),
                hours_sd=float(hours.std(ddof=1)) if hours.size > 1 else 0.0,
                mean_map_m=mean_m,
                p95_map_m=p95_m,
                cycles=cycles,
                saving=saving,
                met=met,
            )
        )
    return out


def _setting_figures(sel: list[TradeoffRow]) -> tuple[int, np.ndarray, float, float, float]:
    """(runs, hours of each run, mean of the map's mean and p95 error, mean cycles)."""
    return (
        len(sel),
        np.array([r["machine_hours"] for r in sel], dtype=np.float64),
        float(np.mean([r["mean_error_map_m"] for r in sel])),
        float(np.mean([r["p95_abs_error_map_m"] for r in sel])),
        float(np.mean([r["cycles"] for r in sel])),
    )


def tradeoff_markdown(
    rows: list[TradeoffRow], *, experiment: str, policy: str, command: str
) -> str:
    """The trade-off table, one line per setting, the baseline first."""
    seeds = sorted({r["seed"] for r in rows})
    lines = [
        f"Trade-off of `{policy}` on `{experiment}`, seeds {seeds[0]}-{seeds[-1]} (the tuning "
        f"seeds), made by `{command}` (errors on the machine's map, mean over the seeds):",
        "",
        "| setting | machine hours | fewer hours than `paper` | mean error [m] | p95 [m] "
        "| cycles | target met |",
        "|---|---|---|---|---|---|---|",
    ]
    for st in tradeoff_summary(rows):
        baseline = st.setting == BASELINE
        saving = "-" if baseline else f"{st.saving:.0%}"
        met = "-" if baseline else ("yes" if st.met else "no")
        lines.append(
            f"| {st.setting} | {st.hours_mean:.2f} ± {st.hours_sd:.2f} | {saving} | "
            f"{st.mean_map_m:.4f} | {st.p95_map_m:.4f} | {st.cycles:.0f} | {met} |"
        )
    return "\n".join(lines)


def tradeoff_png(
    rows: list[TradeoffRow], path: Path | str, *, experiment: str, policy: str
) -> Path:
    """Hours against the map's mean and p95 error per setting, the baseline as a black
    square and the target's hours (30 % under the baseline) as a dashed line."""
    from embank.fabrication.pictures import pyplot, save_png

    plt = pyplot()
    stats = tradeoff_summary(rows)
    base, others = stats[0], stats[1:]
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2))
    errors: tuple[tuple[Callable[[SettingSummary], float], str], ...] = (
        (lambda st: st.mean_map_m, "mean"),
        (lambda st: st.p95_map_m, "p95"),
    )
    for ax, (error_m, name) in zip(axes, errors, strict=True):
        ax.axvline((1 - TARGET_SAVING) * base.hours_mean, color="0.4", ls="--", lw=1)
        ax.axhline(error_m(base), color="0.4", ls=":", lw=1)
        ax.plot(base.hours_mean, error_m(base), "ks", label=f"{BASELINE} (baseline)")
        line = sorted(others, key=lambda st: st.hours_mean)
        ax.plot([s.hours_mean for s in line], [error_m(s) for s in line], "o-", color="#0072b2")
        for i, st in enumerate(others, start=1):
            ax.annotate(
                str(i), (st.hours_mean, error_m(st)), textcoords="offset points", xytext=(5, 4)
            )
        ax.set_xlabel("machine hours (mean over the seeds)")
        ax.set_ylabel(f"{name} |error| on the machine's map [m]")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="best", fontsize=8)
    key_text = "\n".join(f"{i}: {st.setting}" for i, st in enumerate(others, start=1))
    fig.text(0.01, -0.02, key_text, fontsize=8, va="top")
    fig.suptitle(
        f"{policy} on {experiment}: hours against error (dashed: the target's hours, "
        f"dotted: the baseline's error)",
        fontsize=10,
    )
    return save_png(fig, path)
