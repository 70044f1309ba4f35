"""The trade-off between machine hours and error over a policy's settings, on the tuning
seeds (0-4): where the improved policy does not meet the 30 % target, what another
setting buys and what it costs (issue 11, item 5). The baseline runs once per seed, each
setting of the policy on the same seeds.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

from embank.experiments.compare import (
    BASELINE,
    TARGET_SAVING,
    Task,
    row_of,
    run_reports,
    verdict,
)
from embank.experiments.run import ExperimentError

TUNING_SEEDS = tuple(range(0, 5))

Setting = tuple[tuple[str, float], ...]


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
    on_row=None,
) -> list[dict]:
    """One row per run: the baseline on every seed, then each setting of ``policy`` on
    every seed; a row's ``setting`` is its label (the baseline's is its name)."""
    seeds = [int(s) for s in seeds]
    tasks: list[Task] = [(experiment, BASELINE, s, max_cycles, ()) for s in seeds]
    tasks += [(experiment, policy, s, max_cycles, tuple(st)) for st in settings for s in seeds]
    labels = [BASELINE] * len(seeds) + [setting_label(st) for st in settings for _ in seeds]
    rows = []
    for label, report in zip(labels, run_reports(tasks, jobs=jobs), strict=True):
        rows.append({**row_of(report), "setting": label})
        if on_row is not None:
            on_row(rows[-1], report)
    return rows


def gathered_tradeoff_rows(reports: Iterable[dict]) -> list[dict]:
    """The rows of runs made apart (a trade-off's runs/, single runs tagged with their
    ``setting``), in a trade-off's order: the baseline, then the settings by label, seed by
    seed, on the seeds every setting has (so each mean is over the same seeds)."""
    kept: dict[tuple[str, int], dict] = {}
    for report in reports:
        label = report.get("setting", BASELINE if report["policy"] == BASELINE else None)
        if label is None:
            raise ExperimentError(
                f"{report['policy']} seed {report['seed']}: a run of the policy needs its "
                "'setting' (made by 'embank simulate tradeoff -o')"
            )
        kept.setdefault((label, int(report["seed"])), {**row_of(report), "setting": label})
    labels = sorted({k[0] for k in kept}, key=lambda label: (label != BASELINE, label))
    if BASELINE not in labels:
        raise ExperimentError(f"no run of the baseline {BASELINE!r} among the reports")
    seeds = set.intersection(*({s for lab, s in kept if lab == label} for label in labels))
    if not seeds:
        raise ExperimentError("no seed is run by every setting")
    return [kept[(label, s)] for label in labels for s in sorted(seeds)]


def tradeoff_summary(rows: list[dict]) -> list[dict]:
    """Per setting, in the rows' order: mean and sample spread of the hours, mean of the
    map's mean and p95 error, the saving against the baseline and whether the target is met
    (>= 30 % fewer hours at an equal or lower mean and p95 on the map)."""
    out = []
    for label in dict.fromkeys(r["setting"] for r in rows):
        sel = [r for r in rows if r["setting"] == label]
        hours = np.array([r["machine_hours"] for r in sel], dtype=np.float64)
        out.append(
            {
                "setting": label,
                "runs": len(sel),
                "hours_mean": float(hours.mean()),
                "hours_sd": float(hours.std(ddof=1)) if hours.size > 1 else 0.0,
                "mean_map_m": float(np.mean([r["mean_error_map_m"] for r in sel])),
                "p95_map_m": float(np.mean([r["p95_abs_error_map_m"] for r in sel])),
                "cycles": float(np.mean([r["cycles"] for r in sel])),
            }
        )
    if not out or out[0]["setting"] != BASELINE:
        raise ExperimentError(f"the rows must start with the baseline {BASELINE!r}")
    base = out[0]
    keys = ("hours_mean", "mean_map_m", "p95_map_m")
    for st in out:
        st["saving"], _, _, st["met"] = verdict(
            *(st[k] for k in keys), tuple(base[k] for k in keys)
        )
    return out


def tradeoff_markdown(rows: list[dict], *, experiment: str, policy: str, command: str) -> str:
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
        baseline = st["setting"] == BASELINE
        saving = "-" if baseline else f"{st['saving']:.0%}"
        met = "-" if baseline else ("yes" if st["met"] else "no")
        lines.append(
            f"| {st['setting']} | {st['hours_mean']:.2f} ± {st['hours_sd']:.2f} | {saving} | "
            f"{st['mean_map_m']:.4f} | {st['p95_map_m']:.4f} | {st['cycles']:.0f} | {met} |"
        )
    return "\n".join(lines)


def tradeoff_png(rows: list[dict], path, *, experiment: str, policy: str):
    """Hours against the map's mean and p95 error per setting, the baseline as a black
    square and the target's hours (30 % under the baseline) as a dashed line."""
    from embank.fabrication.pictures import pyplot, save_png

    plt = pyplot()
    stats = tradeoff_summary(rows)
    base, others = stats[0], stats[1:]
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2))
    for ax, key, name in ((axes[0], "mean_map_m", "mean"), (axes[1], "p95_map_m", "p95")):
        ax.axvline((1 - TARGET_SAVING) * base["hours_mean"], color="0.4", ls="--", lw=1)
        ax.axhline(base[key], color="0.4", ls=":", lw=1)
        ax.plot(base["hours_mean"], base[key], "ks", label=f"{BASELINE} (baseline)")
        line = sorted(others, key=lambda st: st["hours_mean"])
        ax.plot([s["hours_mean"] for s in line], [s[key] for s in line], "o-", color="#0072b2")
        for i, st in enumerate(others, start=1):
            ax.annotate(
                str(i), (st["hours_mean"], st[key]), textcoords="offset points", xytext=(5, 4)
            )
        ax.set_xlabel("machine hours (mean over the seeds)")
        ax.set_ylabel(f"{name} |error| on the machine's map [m]")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="best", fontsize=8)
    key_text = "\n".join(f"{i}: {st['setting']}" for i, st in enumerate(others, start=1))
    fig.text(0.01, -0.02, key_text, fontsize=8, va="top")
    fig.suptitle(
        f"{policy} on {experiment}: hours against error (dashed: the target's hours, "
        f"dotted: the baseline's error)",
        fontsize=10,
    )
    return save_png(fig, path)
