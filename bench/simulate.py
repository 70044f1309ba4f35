"""Simulator speed: cycles per second of the S-curve mission, with the error causes on
(fabrication/causes.py) beside the earlier model, per policy, in the same run.

    .venv/bin/python bench/simulate.py [--cycles 60] [--repeats 3] [--full]

Prints the median over repeats (seeds 0, 1, ...) of the cycles/s of the first N cycles
(design, site and mission set-up excluded) and the ratio of the causes to the earlier
model; ``--full`` also times one whole S-curve run with the causes on (the issue's bound:
60 s on this machine). Never passes or fails on time.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

# Run as a script, bench/ comes first on sys.path and bench/design.py would shadow the
# design package.
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

MODELS = ("causes", "earlier")


def cycles_per_s(policy: str, model: str, cycles: int, seed: int) -> float:
    from embank.experiments.run import DEFAULT_CAUSES, run_experiment

    marks = []

    def on_cycle(mission, report) -> None:
        marks.append(time.perf_counter())

    causes = DEFAULT_CAUSES if model == "causes" else None
    run_experiment("s-curve", policy, seed, on_cycle=on_cycle, max_cycles=cycles + 1, causes=causes)
    return (len(marks) - 1) / (marks[-1] - marks[0])


def full_run_s(seed: int) -> tuple[float, int]:
    from embank.experiments.run import run_experiment

    start = time.perf_counter()
    result = run_experiment("s-curve", "paper", seed)
    return time.perf_counter() - start, result.mission.cycles


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", type=int, default=60)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--policies", default="paper,lookahead")
    parser.add_argument("--full", action="store_true", help="also time one whole S-curve run")
    args = parser.parse_args()
    for policy in args.policies.split(","):
        results = {}
        for model in MODELS:
            runs = [cycles_per_s(policy, model, args.cycles, seed) for seed in range(args.repeats)]
            results[model] = statistics.median(runs)
            print(
                f"{policy:9s} {model:8s}: {results[model]:6.1f} cycles/s (median of "
                f"{args.repeats}; {1000 / results[model]:.0f} ms per cycle)",
                flush=True,
            )
        print(f"{policy:9s} ratio causes / earlier: {results['causes'] / results['earlier']:.2f}")
    if args.full:
        wall_s, cycles = full_run_s(0)
        print(f"one whole S-curve run (paper, seed 0, causes on): {wall_s:.1f} s, {cycles} cycles")


if __name__ == "__main__":
    main()
