"""Benchmark: design + balance of the S-curve on 0.25 M, 1 M and 4 M cells (median of 5).

    .venv/bin/python bench/design.py [--sizes 250000,1000000,4000000] [--repeat 5]

Two ways to grow the map: "finer", the same 36 m x 30 m synthetic slope at finer and finer
resolution, so the footprint grows with the map (the hard case); "larger", a larger site
at 5 cm around the same 20 m S-curve (the footprint stays). The line has 200 vertices. Prints
each stage's time ("station field": the band of cells within 8 m, design.line.station_band),
the whole revision cold (station band and section model built) and warm (both
cached, as for every later survey of one design), and a baseline measured in the same run:
the brute-force station field over all 200 segments (at the smallest size only).
Target: a balanced revision of a 1 M-cell map in <= 0.1 s.

The design checks stage (design.checks on the revision: flow, swale, capacity, stability)
has the target <= 1 s on a 1 M-cell map; it also times the flow on a survey with 1 cm of
noise (many more pits) and the checks picture. ``--only-checks`` skips the other stages.

``--headline 16000000 [--baseline-src DIR]`` (issue 26): the three figures of the finer case
at that size, each in a process of its own (median of --repeat, wall and CPU): the balanced
revision cold and warm, the design checks of that revision (with a cache warmed by the
revision, as the service's engine has), and the process's peak memory; with --baseline-src
the same figures of the package tree in DIR (``git archive <commit> | tar -x -C DIR``) in
the same run, in turn with this tree's. Targets: <= 1 s cold, <= 0.25 s warm, checks
<= 1 s, peak <= 1.5 GB (the process's resident peak, the map and the cache included,
measured from after the synthetic site is made).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

# this file is named like the package it measures: keep bench/ off the import path
sys.path = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import numpy as np  # noqa: E402

from embank.design import revision as rv  # noqa: E402
from embank.design.balance import solve_balance  # noqa: E402
from embank.design.band_terrain import band_terrain  # noqa: E402
from embank.design.line import station_band, station_offset  # noqa: E402
from embank.design.revision_cache import RevisionCache  # noqa: E402
from embank.design.section import build_section_model  # noqa: E402
from embank.design.spec import parse_spec  # noqa: E402
from embank.design.synthetic import SITE_SIZE_M, s_curve_line, s_curve_spec_doc, sloping_site  # noqa: E402


def median_s(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def brute_force_field(frame, line_xy, chunk=20_000):
    """Distance to every segment, min over all: the baseline."""
    x, y = frame.cell_centers()
    p = np.c_[x.ravel(), y.ravel()]
    a, b = line_xy[:-1], line_xy[1:]
    seg = b - a
    length2 = (seg**2).sum(axis=1)
    out = np.empty(len(p))
    for i in range(0, len(p), chunk):
        q = p[i : i + chunk, None, :]
        t = np.clip(((q - a) * seg).sum(axis=2) / length2, 0, 1)
        out[i : i + chunk] = np.sqrt((((a + t[..., None] * seg) - q) ** 2).sum(axis=2)).min(axis=1)
    return out


def stages(doc, site, repeat):
    spec = parse_spec(doc)
    frame = site.frame
    fig = {}
    fig["station field"] = median_s(
        lambda: station_band(frame, spec.line_xy, max_offset_m=8.0), repeat
    )
    band = station_band(frame, spec.line_xy, max_offset_m=8.0)

    fig["z0"] = median_s(lambda: band_terrain(band, site, spec.line_xy, smoothing_m=1.0), repeat)
    terrain = band_terrain(band, site, spec.line_xy, smoothing_m=1.0)
    fig["section model"] = median_s(lambda: build_section_model(spec, terrain), repeat)
    model = build_section_model(spec, terrain)
    area = frame.cell_area_m2

    swale = rv.swale_side_of(spec, site, terrain)  # made with the section model above

    def soil_state():
        now = rv.band_soil(site, site, terrain)
        fixed = rv.spec_swale_budget(spec, site, site, terrain, swale, now)
        return rv.soil_state(model, now, fixed, 1.05, cell_area_m2=area)

    fig["soil state"] = median_s(soil_state, repeat)
    soil = soil_state()

    def solve():
        return solve_balance(model, soil, bounds=spec.balance.bounds, initial=0.7)

    fig["balance (brentq)"] = median_s(solve, repeat)
    sol = solve()
    fig["_evaluations"] = sol.evaluations
    fig["_band"] = band.flat.size
    fig["_var"] = model.var.size
    return fig


def median_wall_cpu_s(fn, repeat: int) -> tuple[float, float]:
    """(median wall time, median CPU time of this process) [s]: the CPU time shows the cost
    when other jobs share the cores (the checks run on one thread)."""
    wall, cpu = [], []
    for _ in range(repeat):
        w0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - w0)
        cpu.append(time.process_time() - c0)
    return statistics.median(wall), statistics.median(cpu)


def checks_stage(doc: dict, site, result, repeat: int) -> None:
    """Times of the design checks of one revision (design.checks), target <= 1 s at 1 M cells."""
    from embank.design.checks import design_checks
    from embank.design.pictures import checks_png
    from embank.terrain.hydrology import filled_surface, surface_flow

    spec = parse_spec(doc)
    built = site.with_z(site.z_m)  # another map object: the built surface is checked too
    rng = np.random.default_rng(0)
    noisy = site.with_z(site.z_m + rng.normal(0.0, 0.01, site.z_m.shape).astype(np.float32))
    rows = [
        ("checks: flow", lambda: surface_flow(result.desired), "terrain.hydrology, desired map"),
        ("checks: fill only", lambda: filled_surface(built), "the built map's ponds"),
        ("checks, design", lambda: design_checks(spec, result), "flow, swale, capacity, faces"),
        ("checks, + built", lambda: design_checks(spec, result, current=built), "and a built map"),
        ("flow, noisy survey", lambda: surface_flow(noisy), "1 cm noise: many more pits"),
    ]
    figures = {}
    for name, fn, note in rows:
        wall, cpu = median_wall_cpu_s(fn, repeat)
        figures[name] = (wall, cpu)
        print(f"  {name:<18} {wall * 1e3:8.1f} ms wall {cpu * 1e3:8.1f} ms cpu   ({note})")
    checks = design_checks(spec, result)
    wall, cpu = median_wall_cpu_s(lambda: checks_png(result.desired, checks), 1)
    print(f"  checks picture     {wall * 1e3:8.1f} ms wall {cpu * 1e3:8.1f} ms cpu   (once)")
    print(f"  checks counts      {checks.report['counts']}")
    if abs(site.frame.cell_count - 1_000_000) < 10_000:
        for name in ("checks, design", "checks, + built"):
            wall, cpu = figures[name]
            verdict = "met" if wall <= 1.0 else "MISSED"
            print(
                f"  target <= 1 s, {name} of a 1 M-cell site: {verdict} "
                f"({wall:.2f} s wall, {cpu:.2f} s cpu)"
            )


def make_site(n: int, mode: str):
    """finer: the 36 m x 30 m site at a finer resolution; larger: a larger site at 5 cm."""
    if mode == "finer":
        return sloping_site(resolution_m=math.sqrt(SITE_SIZE_M[0] * SITE_SIZE_M[1] / n))
    side_m = math.sqrt(n) * 0.05
    return sloping_site(resolution_m=0.05, size_m=(side_m, side_m))


def run_size(
    n: int,
    mode: str,
    doc: dict,
    line: np.ndarray,
    repeat: int,
    *,
    baseline: bool,
    only_checks: bool = False,
) -> None:
    site = make_site(n, mode)
    frame = site.frame
    res = frame.resolution_m
    print(
        f"\n[{mode}] {frame.cell_count:,} cells ({frame.rows} x {frame.cols} @ {res * 100:.2f} cm,"
        f" {frame.length_x_m:.0f} m x {frame.length_y_m:.0f} m)"
    )
    if only_checks:
        checks_stage(doc, site, rv.compute_revision(doc, site, site), repeat)
        return
    fig = stages(doc, site, repeat)
    print(
        f"  band cells {fig.pop('_band'):,}, var cells {fig.pop('_var'):,}, evaluations {fig.pop('_evaluations')}"
    )
    for name, seconds in fig.items():
        print(f"  {name:<18} {seconds * 1e3:8.1f} ms")

    cache = RevisionCache()

    def cold():
        cache.clear()
        return rv.compute_revision(doc, site, site, cache=cache)

    cold_s = median_s(cold, repeat)
    warm_s = median_s(lambda: rv.compute_revision(doc, site, site, cache=cache), repeat)
    result = rv.compute_revision(doc, site, site)
    print(
        f"  revision cold      {cold_s * 1e3:8.1f} ms   (balanced={result.balanced}, h={result.free_value:.4f} m)"
    )
    print(f"  revision warm      {warm_s * 1e3:8.1f} ms   (section model cached: a later survey)")
    checks_stage(doc, site, result, repeat)
    if abs(frame.cell_count - 1_000_000) < 10_000:
        for name, seconds in (("cold", cold_s), ("warm", warm_s)):
            verdict = "met" if seconds <= 0.1 else "MISSED"
            print(
                f"  target <= 100 ms, balanced 1 M-cell revision {name}: {verdict} ({seconds * 1e3:.0f} ms)"
            )
    full_s = median_s(lambda: station_offset(frame, line), repeat)
    print(f"  station field, whole map {full_s * 1e3:8.1f} ms")
    if baseline:
        base_s = median_s(lambda: brute_force_field(frame, line), 1)
        print(
            f"  baseline brute-force field, whole map {base_s * 1e3:8.1f} ms: ratio {base_s / full_s:.1f}x"
        )


def headline_figures(n: int, repeat: int) -> dict:
    """Cold, warm and checks [s] (median wall, median CPU) of the finer case on n cells, and
    the peak resident memory [MB] of this process: the site, the revision and its checks."""
    from embank.design.checks import design_checks

    site = make_site(n, "finer")
    doc = s_curve_spec_doc(s_curve_line(vertices=200))
    cache = RevisionCache()

    def cold():
        cache.clear()
        return rv.compute_revision(doc, site, site, cache=cache)

    peak_from_here()
    fig = {"cells": site.frame.cell_count, "cold": median_wall_cpu_s(cold, repeat)}
    result = rv.compute_revision(doc, site, site, cache=cache)
    fig["warm"] = median_wall_cpu_s(
        lambda: rv.compute_revision(doc, site, site, cache=cache), repeat
    )
    fig["revision_mb"] = peak_from_here()
    spec = parse_spec(doc)
    fig["checks"] = median_wall_cpu_s(lambda: design_checks(spec, result, cache=cache), repeat)
    fig["checks_mb"] = peak_from_here()
    fig["band"] = int(rv.spec_band(spec, site.frame).flat.size)
    return fig


def peak_from_here() -> float:
    """The process's peak resident memory [MB] since the last call (Linux: VmHWM, reset
    through /proc/self/clear_refs), so the synthetic site's own making is left out."""
    with open("/proc/self/status") as status:
        peak = next(int(line.split()[1]) for line in status if line.startswith("VmHWM:"))
    with open("/proc/self/clear_refs", "w") as clear:
        clear.write("5")
    return peak / 1024


def headline(n: int, repeat: int, baseline_src: str | None) -> None:
    """headline_figures of this tree (and of baseline_src), each in a fresh process."""
    trees = [("this tree", None)] + ([("baseline", baseline_src)] if baseline_src else [])
    for name, src in trees:
        env = dict(os.environ)
        if src is not None:
            env["PYTHONPATH"] = os.path.abspath(src)
        out = subprocess.run(
            [sys.executable, __file__, "--figures", str(n), "--repeat", str(repeat)],
            env=env,
            check=True,
            capture_output=True,
            text=True,
        ).stdout
        fig = json.loads(out.splitlines()[-1])
        parts = ", ".join(
            f"{k} {fig[k][0]:.3f} s ({fig[k][1]:.3f} s CPU)" for k in ("cold", "warm", "checks")
        )
        print(
            f"[finer {fig['cells']:,} cells, band {fig['band']:,}] {name}: {parts}; "
            f"peak memory {fig['revision_mb']:.0f} MB in the revisions (the cache holding its "
            f"model), {fig['checks_mb']:.0f} MB in the checks (median of {repeat}; load "
            f"{os.getloadavg()[0]:.1f})"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="250000,1000000,4000000")
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument(
        "--modes", default="finer,larger", help="finer and/or larger (see make_site)"
    )
    parser.add_argument("--only-checks", action="store_true", help="the design checks stage only")
    parser.add_argument("--headline", type=int, help="the issue 26 figures at this size")
    parser.add_argument("--baseline-src", help="a package tree to measure beside this one")
    parser.add_argument("--figures", type=int, help=argparse.SUPPRESS)  # one headline process
    args = parser.parse_args()
    if args.figures:
        print(json.dumps(headline_figures(args.figures, args.repeat)))
        return
    if args.headline:
        headline(args.headline, args.repeat, args.baseline_src)
        return
    line = s_curve_line(vertices=200)
    doc = s_curve_spec_doc(line)
    for mode in args.modes.split(","):
        for i, n in enumerate(int(v) for v in args.sizes.split(",")):
            run_size(
                n,
                mode,
                doc,
                line,
                args.repeat,
                baseline=i == 0 and mode == "finer" and not args.only_checks,
                only_checks=args.only_checks,
            )


if __name__ == "__main__":
    main()
