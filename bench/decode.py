"""Benchmark of survey decoding in a worker process against decoding in the request thread.

    .venv/bin/python bench/decode.py [--repeat 5]

For each upload (a 1 M-point LAZ, a 1 M-cell deflated GeoTIFF and NPY, a 65 k-cell NPY and
map JSON, all on a 1000 x 1000 site at 0.1 m) it times ``service.ingest.decodes.InProcessDecoder``
and ``ProcessDecoder`` (one warm worker, every upload sent to it), and prints the median
wall and CPU time of this process, their ratio, the worker's peak RSS over the runs, and the
longest stall another thread of this process saw during a decode (it sleeps 1 ms in a loop:
a decode holding the GIL stalls it). The machine may be shared: the load average is printed
with the figures, CPU time is the steadier one.
"""

from __future__ import annotations

import argparse
import io
import os
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from embank.service.ingest.decodes import InProcessDecoder, ProcessDecoder
from embank.terrain.frame import MapFrame
from embank.terrain.io.limits import ReadLimits

SITE = MapFrame(0.0, 0.0, 0.1, 1000, 1000, None)


class StallMeter:
    """A thread sleeping 1 ms in a loop; the longest gap between its wake-ups [s]."""

    def __init__(self):
        self.longest_s = 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()

    def _loop(self) -> None:
        last = time.perf_counter()
        while not self._stop.is_set():
            time.sleep(0.001)
            now = time.perf_counter()
            self.longest_s = max(self.longest_s, now - last)
            last = now


def uploads(tmp: Path) -> list[tuple[str, str, bytes, MapFrame]]:
    """(name, format, body, site frame) of each upload."""
    from embank.schemas.maps import MapPayload
    from embank.terrain.elevation_map import ElevationMap
    from embank.terrain.io.geotiff import geotiff_bytes
    from embank.terrain.io.las import write_las

    rng = np.random.default_rng(0)
    z = (0.02 * np.arange(1000)[None, :] + rng.normal(0, 0.01, (1000, 1000))).astype(np.float32)
    xy = rng.uniform(0.0, 100.0, size=(1_000_000, 2))
    laz = write_las(tmp / "cloud.laz", np.column_stack([xy, 0.02 * xy[:, 0]]), point_format=6)
    small_site = MapFrame(0.0, 0.0, 0.1, 256, 256, None)
    small = ElevationMap(small_site, z[:256, :256])
    npy, npy_small = io.BytesIO(), io.BytesIO()
    np.save(npy, z.astype(np.float64))
    np.save(npy_small, z[:256, :256].astype(np.float64))
    return [
        ("LAZ 1 M points", "laz", laz.read_bytes(), SITE),
        ("GeoTIFF 1 M cells", "tif", geotiff_bytes(ElevationMap(SITE, z)), SITE),
        ("NPY 1 M cells", "npy", npy.getvalue(), SITE),
        ("NPY 65 k cells (256 x 256)", "npy", npy_small.getvalue(), small_site),
        (
            "map JSON 65 k cells",
            "json",
            MapPayload.from_domain(small).model_dump_json().encode(),
            small_site,
        ),  # fmt: skip
    ]


def timed(decoder, fmt: str, body: bytes, frame: MapFrame, repeat: int):
    """(median wall [s], median CPU of this process [s], longest stall of another thread [s])."""
    wall, cpu, stall = [], [], []
    for _ in range(repeat):
        with StallMeter() as meter:
            w0, c0 = time.perf_counter(), time.process_time()
            decoder.decode(
                body, fmt, frame, limits=ReadLimits(), timeout_s=120, stopping=lambda: False
            )
            wall.append(time.perf_counter() - w0)
            cpu.append(time.process_time() - c0)
        stall.append(meter.longest_s)
    return statistics.median(wall), statistics.median(cpu), max(stall)


def worker_peak_mib(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args(argv)
    local = InProcessDecoder()
    pool = ProcessDecoder(processes=1, memory_bytes=2 * 1024**3, in_process_bytes=0)
    with tempfile.TemporaryDirectory() as tmp:
        cases = uploads(Path(tmp))
    print(f"load average {os.getloadavg()[0]:.2f} at the start; repeat {args.repeat}")
    print(f"{'upload':28s} {'bytes':>10s} {'in-process':>16s} {'worker':>16s} {'ratio':>6s}"
          f" {'worker peak':>11s} {'stall in/worker':>16s}")  # fmt: skip
    try:
        for name, fmt, body, frame in cases:
            timed(pool, fmt, body, frame, 1)  # warm: the worker imports the format's reader
            timed(local, fmt, body, frame, 1)
            (pid,) = pool.worker_pids()
            Path(f"/proc/{pid}/clear_refs").write_text("5")
            w_in, c_in, s_in = timed(local, fmt, body, frame, args.repeat)
            w_out, c_out, s_out = timed(pool, fmt, body, frame, args.repeat)
            print(
                f"{name:28s} {len(body):>10,d} {w_in:7.3f}s/{c_in:6.3f}c {w_out:7.3f}s/{c_out:6.3f}c"
                f" {w_out / w_in:5.2f}x {worker_peak_mib(pid):8.0f} MiB"
                f" {s_in:7.3f}/{s_out:6.3f} s"
            )
    finally:
        pool.close()
    print(f"load average {os.getloadavg()[0]:.2f} at the end (s: wall, c: CPU of this process)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
