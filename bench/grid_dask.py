"""Benchmark: a tiled survey gridded on Dask with 1 and 2 workers (issue 33.4).

A synthetic drone survey (rolling ground, 2 cm noise, 5 % vegetation, 1,000 points per m²)
written as K LAZ tiles in EPSG:2056, gridded at 0.1 m by terrain.io.gridding_dask on a
LocalCluster of 1 and of 2 single-threaded worker processes, into a COG. Measured in the
same run, on the same tiles:

* the bare decode rate: laspy + lazrs reading the tiles' x, y, z alone (terrain.io's
  reader, in a fresh process), the ceiling of one worker;
* the machine's own speed-up from 1 to 2 processes decoding the tiles (a shared machine
  under load gives less than 2x to anyone);
* the one-process gridding of the same tiles (terrain.io.tiles.grid_tiles), whose map the
  Dask COG must equal bit for bit (checked, unless --no-check).

Printed: the median seconds of --repeats runs, the speed-up from 1 to 2 workers, points/s
per worker against the bare decode rate, and the peak RSS of each worker (its VmHWM, over
its runs) and of this process. LAZ decoding is held to one thread per process
(RAYON_NUM_THREADS=1, lazrs' thread pool) so that a worker is one core, as the bare decode.

Targets (issue 33): >= 1.7x from 1 to 2 workers, >= 0.8x the bare decode rate per worker,
peak RSS per worker <= 2 GB at 200 M points from 40 tiles; figures are printed even when
missed. The defaults (20 M points, 8 tiles) finish in a few minutes on the 2-core machine.

    .venv/bin/python bench/grid_dask.py [--points 20000000] [--tiles 8] [--repeats 3]
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("RAYON_NUM_THREADS", "1")  # before lazrs starts its pool; workers inherit

X0, Y0 = 2_683_000.0, 1_247_000.0
POINTS_PER_M2 = 1_000
RESOLUTION_M = 0.1


def write_tiles(folder: Path, points: int, tiles: int, seed: int = 0) -> list[str]:
    """K square-ish LAZ tiles in a grid covering points / 1000 m², written tile by tile."""
    import numpy as np

    from embank.terrain.io.las import write_las
    from embank.terrain.synthetic import rolling_ground_m

    area_m2 = points / POINTS_PER_M2
    cols = max(1, round(math.sqrt(tiles)))
    while tiles % cols:
        cols -= 1
    rows = tiles // cols
    side_m = math.sqrt(area_m2)
    tile_x_m, tile_y_m = side_m / cols, side_m / rows
    per_tile = points // tiles
    paths = []
    for i in range(tiles):
        rng = np.random.default_rng(seed + i)
        x = (i % cols) * tile_x_m + rng.uniform(0.0, tile_x_m, per_tile)
        y = (i // cols) * tile_y_m + rng.uniform(0.0, tile_y_m, per_tile)
        z = rolling_ground_m(x, y) + rng.normal(0.0, 0.02, per_tile)
        plants = rng.random(per_tile) < 0.05
        z[plants] += rng.uniform(0.1, 2.0, int(plants.sum()))
        xyz = np.column_stack([x + X0, y + Y0, z + 450.0])
        paths.append(str(write_las(folder / f"tile_{i:03d}.laz", xyz, crs="EPSG:2056")))
    return paths


def bare_decode_seconds(paths: list[str]) -> tuple[float, float]:
    """Wall and CPU seconds of reading every tile's x, y, z in this process (terrain.io's
    LAZ reader)."""
    from embank.terrain.io import open_points

    started, cpu = time.perf_counter(), _cpu_seconds()
    for path in paths:
        for _ in open_points(path).chunks(2_000_000):
            pass
    return time.perf_counter() - started, _cpu_seconds() - cpu


def one_process(paths: list[str], stat: str):
    from embank.terrain.gridding_tiles import GridOptions
    from embank.terrain.io.tiles import grid_tiles, open_tiles

    survey = open_tiles(paths)
    frame = survey.frame(resolution_m=RESOLUTION_M)
    started = time.perf_counter()
    elevation, _ = grid_tiles(survey, frame, GridOptions(stat))
    return time.perf_counter() - started, elevation


def on_dask(paths: list[str], workers: int, stat: str, repeats: int, folder: Path) -> dict:
    """Median seconds over repeats on a fresh LocalCluster, and its workers' peak RSS."""
    from embank.terrain.gridding_tiles import GridOptions
    from embank.terrain.io.gridding_dask import dask_client, grid_tiles_on_dask

    seconds, cpu = [], []
    output = folder / f"dask_{workers}.tif"
    options = GridOptions(stat)
    with dask_client(None, n_workers=workers) as client:
        client.wait_for_workers(workers)
        # warm-up on the first tile: the workers' imports are not part of the timed work
        grid_tiles_on_dask(client, paths[:1], output, resolution_m=RESOLUTION_M, options=options)
        for _ in range(repeats):
            cpu_before = client.run(_cpu_seconds)
            started = time.perf_counter()
            grid_tiles_on_dask(client, paths, output, resolution_m=RESOLUTION_M, options=options)
            seconds.append(time.perf_counter() - started)
            cpu_after = client.run(_cpu_seconds)
            cpu.append(sum(cpu_after[w] - cpu_before[w] for w in cpu_after))
        rss = client.run(_high_water_mb)
    return {
        "seconds": statistics.median(seconds),
        "runs": seconds,
        "cpu_seconds": statistics.median(cpu),
        "rss_mb": rss,
        "cog": output,
    }


def _peak_rss_mb() -> float:
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # kB on Linux


def _high_water_mb() -> float:
    """Peak RSS of this process's own memory (VmHWM). getrusage's ru_maxrss would not do in
    a worker: Linux keeps it across fork and exec, so it starts at the parent's RSS."""
    with open("/proc/self/status") as status:
        line = next(line for line in status if line.startswith("VmHWM:"))
    return int(line.split()[1]) / 1024.0


def _cpu_seconds() -> float:
    """User + system CPU seconds of this process, all its threads."""
    import resource

    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def _decode_in_fresh_process(paths: list[str], repeats: int) -> list[float]:
    code = (
        "import sys, json; sys.path.insert(0, 'bench'); import grid_dask as g; "
        f"print(json.dumps([g.bare_decode_seconds({paths!r}) for _ in range({repeats})]))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], check=True, capture_output=True, text=True
    ).stdout
    import json

    return json.loads(out.strip().splitlines()[-1])


def machine_ratio(paths: list[str]) -> float:
    """The machine's own speed-up for this work: two processes decoding half the tiles each
    against one process decoding them all (wall time, same run)."""
    code = "import sys; sys.path.insert(0, 'bench'); import grid_dask as g; "

    def run(*halves: list[str]) -> float:
        started = time.perf_counter()
        procs = [
            subprocess.Popen([sys.executable, "-c", code + f"g.bare_decode_seconds({h!r})"])
            for h in halves
        ]
        for proc in procs:
            proc.wait()
        return time.perf_counter() - started

    return run(paths) / run(paths[0::2], paths[1::2])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=20_000_000)
    parser.add_argument("--tiles", type=int, default=8)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--stat", default="lowest-cluster")
    parser.add_argument("--folder", help="keep (or reuse) the tiles here")
    parser.add_argument("--no-check", action="store_true", help="skip the one-process map")
    args = parser.parse_args()
    load = os.getloadavg()[0]
    print(f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, load {load:.1f}")
    with tempfile.TemporaryDirectory() as scratch:
        folder = Path(args.folder or scratch)
        folder.mkdir(parents=True, exist_ok=True)
        paths = sorted(str(p) for p in folder.glob("tile_*.laz"))
        if len(paths) != args.tiles:
            started = time.perf_counter()
            paths = write_tiles(folder, args.points, args.tiles)
            print(f"wrote {args.tiles} LAZ tiles in {time.perf_counter() - started:.1f} s")
        from embank.terrain.io.tiles import open_tiles

        points = open_tiles(paths).point_count or 0
        size_mb = sum(Path(p).stat().st_size for p in paths) / 1e6
        print(f"{points:,} points in {len(paths)} tiles ({size_mb:.0f} MB of LAZ), {args.stat}")
        decodes = _decode_in_fresh_process(paths, args.repeats)
        decode = statistics.median(wall for wall, _ in decodes)
        decode_cpu = statistics.median(cpu for _, cpu in decodes)
        decode_rate, decode_cpu_rate = points / decode, points / decode_cpu
        print(
            f"bare decode (1 process, 1 thread): {decode:.2f} s, {decode_rate / 1e6:.2f} M pt/s; "
            f"{decode_cpu:.2f} CPU s, {decode_cpu_rate / 1e6:.2f} M pt per CPU s"
        )
        runs = {w: on_dask(paths, w, args.stat, args.repeats, folder) for w in (1, 2)}
        for workers, run in runs.items():
            rate = points / run["seconds"] / workers
            cpu_rate = points / run["cpu_seconds"]
            rss = ", ".join(f"{mb:.0f}" for mb in run["rss_mb"].values())
            print(
                f"dask, {workers} worker(s): {run['seconds']:.2f} s "
                f"(runs {', '.join(f'{s:.2f}' for s in run['runs'])}), "
                f"{rate / 1e6:.2f} M pt/s per worker = {rate / decode_rate:.2f}x bare decode; "
                f"workers' CPU {run['cpu_seconds']:.2f} s, {cpu_rate / 1e6:.2f} M pt per CPU s "
                f"= {cpu_rate / decode_cpu_rate:.2f}x bare decode's; peak RSS per worker {rss} MB"
            )
        print(
            f"speed-up 1 -> 2 workers: {runs[1]['seconds'] / runs[2]['seconds']:.2f}x "
            f"(the machine's own for 1 -> 2 decoding processes: {machine_ratio(paths):.2f}x)"
        )
        if not args.no_check:
            import numpy as np

            from embank.terrain.io import read_map

            seconds, expected = one_process(paths, args.stat)
            same = all(
                np.array_equal(read_map(run["cog"]).z_m, expected.z_m, equal_nan=True)
                for run in runs.values()
            )
            print(
                f"one process: {seconds:.2f} s ({points / seconds / 1e6:.2f} M pt/s); "
                f"Dask COGs bit-identical to it: {'yes' if same else 'NO'}"
            )
        print(f"peak RSS of this process: {_peak_rss_mb():.0f} MB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
