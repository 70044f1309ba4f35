"""Benchmark of the preview's compute in process: a slider moving a section parameter on a 1 M-cell site.

    .venv/bin/python bench/preview.py [--repeat 9] [--callgrind] [--http N]

The site, design and engine of ``bench/service.py`` (1000 x 1000 cells, the S-curve) with the
service's engine (service.pipeline.engine.DesignPackageEngine, the engine's RevisionCache warm), timed
per preview as the route computes it (``compute``, which makes no design checks) plus its
summary, for:

* uncached: a fresh RevisionCache per preview, the baseline measured in the same run;
* the spec unchanged (the section model cached);
* crest.width_m moving (the band terrain, band soil and swale side cached, the embankment
  side's section model made);
* swale.depth_m moving (both sides of the section made).

Prints median wall and CPU time (the machine is shared: CPU time is the steadier figure) and
the ratio against the uncached path, with the load average. ``--callgrind`` also counts the
instructions of one uncached and one moved preview with valgrind (the difference of runs of 1
and 3 previews, so the set-up cancels), the figure load does not move. ``--http N`` also
starts bench/service.py's server (SQLite, the real engine) on the same site and design, posts
N summary previews moving crest.width_m and prints the server's CPU time per preview (from
/proc) beside what the idle server spends in as long.
"""

from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

from embank.design.overrides import spec_with_overrides  # noqa: E402
from embank.design.synthetic import s_curve_spec_doc  # noqa: E402
from embank.service.pipeline.engine import DesignPackageEngine  # noqa: E402
from embank.terrain.elevation_map import ElevationMap  # noqa: E402
from embank.terrain.frame import MapFrame  # noqa: E402

ROWS = COLS = 1000
RES_M = 0.036  # as bench/service.py


def site_map() -> ElevationMap:
    """The terrain of bench/service.py's site (a slope with a few cm of undulation)."""
    x = (np.arange(COLS) + 0.5) * RES_M
    y = (np.arange(ROWS) + 0.5) * RES_M
    xx, yy = np.meshgrid(x, y)
    z = 450.0 - 0.04 * xx + 0.03 * yy + 0.03 * np.sin(xx / 3.1) * np.cos(yy / 2.3)
    return ElevationMap(MapFrame(0.0, 0.0, RES_M, ROWS, COLS), z.astype(np.float32))


class Slider:
    """Previews of one design as the route computes them, a parameter moving each time."""

    def __init__(self, site: ElevationMap):
        self.site = site
        self.doc = s_curve_spec_doc()
        self.engine = DesignPackageEngine()
        self.engine.compute(self.doc, site, site)  # the caches warm
        self.moves = 0

    def preview(self, field: str | None, *, fresh: bool = False):
        if fresh:
            self.engine = DesignPackageEngine()
        doc = self.doc
        if field is not None:
            self.moves += 1
            base = {"crest.width_m": 0.6, "swale.depth_m": 0.45}[field]
            doc = spec_with_overrides(doc, {field: base + 0.01 * (self.moves % 10 + 1)})
        self.engine.parse(doc)
        result = self.engine.compute(doc, self.site, self.site)
        return result.volumes.as_dict()


CASES = {
    "uncached (fresh cache)": dict(field="crest.width_m", fresh=True),
    "spec unchanged": dict(field=None),
    "crest.width_m moving": dict(field="crest.width_m"),
    "swale.depth_m moving": dict(field="swale.depth_m"),
}


def _bench_module(name: str):
    """bench/<name>.py as a module (bench/design.py's timer, bench/service.py's server)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(f"bench_{name}", ROOT / "bench" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def process_cpu_s(pid: int) -> float:
    """User + system CPU time of a process [s] (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def server_cpu_per_preview_s(previews: int) -> tuple[float, float, float]:
    """(server CPU per preview, the idle server's CPU over as long, median wall) [s]: a client
    posts summary previews moving crest.width_m by 1 mm each to bench/service.py's server
    (SQLite, the real engine, warm) on the site of this benchmark."""
    import httpx

    service = _bench_module("service")
    databases = service.make_databases()
    url, _ = databases["sqlite"]
    token = service.admin_token(url)
    proc, base = service.start_server(url, "design")
    frame = {"origin_x_m": 0.0, "origin_y_m": 0.0, "resolution_m": RES_M}
    try:
        with httpx.Client(
            base_url=base, headers={"Authorization": f"Bearer {token}"}, timeout=300
        ) as c:
            site = {"name": "s", "frame": {**frame, "rows": ROWS, "cols": COLS}}
            c.post("/v1/sites", json=site).raise_for_status()
            survey = service.npy(site_map().z_m)
            c.post(
                "/v1/sites/s/surveys", content=survey, params={"format": "npy"}
            ).raise_for_status()
            d = c.post("/v1/sites/s/designs", json={"name": "b", "spec": s_curve_spec_doc()})
            d.raise_for_status()
            path = f"/v1/sites/s/designs/{d.json()['id']}"
            while not c.get(f"{path}/revisions", params={"after": 0, "timeout": 30}).json():
                pass

            def post(i: int) -> None:
                width = {"crest.width_m": {"value": 0.6 + 0.001 * i}}
                r = c.post(
                    f"{path}/preview", json={"overrides": width}, params={"format": "summary"}
                )
                r.raise_for_status()

            for i in range(3):  # the caches warm
                post(i)
            cpu0, wall = process_cpu_s(proc.pid), []
            for i in range(previews):
                started = time.perf_counter()
                post(3 + i)
                wall.append(time.perf_counter() - started)
            busy = process_cpu_s(proc.pid) - cpu0
            idle0 = process_cpu_s(proc.pid)
            time.sleep(sum(wall))
            idle = process_cpu_s(proc.pid) - idle0
    finally:
        proc.terminate()
        proc.wait(timeout=60)
        for _, drop in databases.values():  # PostgreSQL's, made with it, too
            drop()
    return busy / previews, idle / previews, statistics.median(wall)


timed = _bench_module("design").median_wall_cpu_s  # times the previews here too


def instructions(case: str, previews: int) -> int:
    """Instructions valgrind counts for the whole script with previews of case (--inner)."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "callgrind.out"
        subprocess.run(
            [
                "valgrind",
                "--tool=callgrind",
                f"--callgrind-out-file={out}",
                sys.executable,
                __file__,
                "--inner",
                case,
                str(previews),
            ],
            check=True,
            capture_output=True,
        )
        match = re.search(r"^(?:summary|totals): (\d+)", out.read_text(), re.M)
        if match is None:
            raise RuntimeError("no instruction total in the callgrind output")
        return int(match.group(1))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=9)
    parser.add_argument("--callgrind", action="store_true")
    parser.add_argument(
        "--http", type=int, default=0, metavar="N", help="also N previews over HTTP (server CPU)"
    )
    parser.add_argument("--inner", nargs=2, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.inner:
        slider = Slider(site_map())
        for _ in range(int(args.inner[1])):
            slider.preview(**CASES[args.inner[0]])
        return
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}")
    slider = Slider(site_map())
    print(f"site {ROWS} x {COLS} = {ROWS * COLS:,} cells, the S-curve; median of {args.repeat}")
    figures = {}
    for name, case in CASES.items():
        figures[name] = timed(lambda case=case: slider.preview(**case), args.repeat)
    base_wall, base_cpu = figures["uncached (fresh cache)"]
    for name, (wall, cpu) in figures.items():
        print(
            f"  {name:<26} wall {wall * 1e3:7.1f} ms  CPU {cpu * 1e3:7.1f} ms  "
            f"(uncached / this: wall {base_wall / wall:5.2f}x, CPU {base_cpu / cpu:5.2f}x)"
        )
    print(f"  load average at the end {os.getloadavg()[0]:.2f}")
    if args.callgrind:
        counts = {}
        for name in ("uncached (fresh cache)", "crest.width_m moving", "swale.depth_m moving"):
            counts[name] = (instructions(name, 3) - instructions(name, 1)) / 2
        base = counts["uncached (fresh cache)"]
        for name, count in counts.items():
            print(
                f"  callgrind {name:<24} {count / 1e6:8.0f} M instructions per preview "
                f"(uncached / this {base / count:5.2f}x)"
            )
    if args.http:
        busy, idle, wall = server_cpu_per_preview_s(args.http)
        print(
            f"  over HTTP ({args.http} summary previews, crest.width_m moving, SQLite): server CPU "
            f"{busy * 1e3:.1f} ms per preview, of which {idle * 1e3:.1f} ms the idle server "
            f"spends in as long (its job worker polling); wall median {wall * 1e3:.0f} ms; "
            f"load average {os.getloadavg()[0]:.2f}"
        )


if __name__ == "__main__":
    main()
