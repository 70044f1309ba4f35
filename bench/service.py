"""Benchmark of the design service against a real uvicorn on loopback (issue 5, item 9).

Prints, for SQLite and PostgreSQL:
* upload of a 1 M-cell survey (NPY, 1000 x 1000) until its revision is available: p50 and p95
  over 20 uploads, with a flat engine (desired = survey: the service's own cost) and with the
  real design engine (S-curve, design.revision); the ratio design / flat;
* the preview of the same design (``POST .../preview``, crest.width_m moved like a slider,
  the line unchanged) after its uploads, warm: median and p95, as summary, with the
  desired map as NPY and as map JSON of every 4th cell (``?step=4``), beside the full
  revision of the same run;
* 304 polls per second of ``GET .../revisions/latest`` with If-None-Match from 20 concurrent
  pollers, and the ratio against ``GET /healthz`` (no database, no auth) in the same run.

* (issue 15) revisions per second of the real design on PostgreSQL, 4 sites x 1 M cells, for
  1, 2 and 4 workers in one process and in as many processes (``--sections parallel``;
  every layout ``--parallel-repeats`` times in turn, medians and per-run ratios), beside
  the machine's own ratio for the same work in 2 processes against 1 with no service
  (``--pure``), measured in each repeat;
* SQLite upload latency on site B, idle and while site A computes a slow revision
  (``other-site``);
* (issue 26) the revision's critical path (``critical``): upload -> revision (stored and
  announced, the machine's map) p50 / p95 with the flat and the real design engine, and
  upload -> its design checks stored, on the bench survey and on one with 5 mm of noise;
  ``--rounds`` rounds of ``--critical-uploads`` uploads, the median of the rounds' figures;
* 200 SSE + 100 long-poll watchers, in their own process: 200 connects until each first
  byte, idle CPU, upload p50/p95 with and without them, upload -> revision event p95
  (``watchers``; ``--watch-rounds`` rounds of ``--watch-uploads`` uploads, medians).

Run: ``.venv/bin/python bench/service.py [--sections uploads,parallel,other-site,watchers]
[--uploads 20] [--design-uploads 10] [--seconds 5] [--backends sqlite,postgres]``;
``--sections critical [--rounds 3] [--critical-uploads 10]`` for the critical path.
The server runs in a subprocess (``bench/service.py --serve``) so client and server do not
share one interpreter; it is served as ``embank serve`` serves (service.http.serving.serve: its
long-lived objects frozen once started).
"""

from __future__ import annotations

import argparse
import asyncio
import io
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
PG_ADMIN_DSN = "postgresql://postgres@127.0.0.1:5432/test"
ROWS = COLS = 1000
RES_M = 0.036


class FlatEngine:
    """desired = current: what the service costs around the design computation."""

    def parse(self, spec_doc):
        return {"kind": "flat"}

    def compute(self, spec_doc, original, current):
        from embank.design.result import RevisionResult, Volumes

        volumes = Volumes(cut_m3=0.0, fill_m3=0.0, swell_factor=1.0)
        part = np.zeros(current.frame.shape, np.uint8)
        return RevisionResult(current, part, np.zeros((2, 2)), volumes, "none", 0.0, True, 0.0)

    def export(self, *args, **kwargs):
        raise NotImplementedError

    def picture(self, *args, **kwargs):
        raise NotImplementedError


class SleepyEngine(FlatEngine):
    """The flat engine, but a spec {"sleep_s": t} computes for t seconds (a slow revision)."""

    def compute(self, spec_doc, original, current):
        time.sleep(float(spec_doc.get("sleep_s", 0.0)))
        return super().compute(spec_doc, original, current)


def serve(
    url: str, port: int, engine: str, workers: int = 1, poll_interval_s: float = 0.02
) -> None:
    from embank.service.http.app import create_app
    from embank.service.http.serving import serve as serve_app
    from embank.service.settings import Settings

    settings = Settings(
        database_url=url, poll_interval_s=poll_interval_s, log_level="WARNING", workers=workers
    )
    engines = {"flat": FlatEngine, "sleepy": SleepyEngine}
    if engine == "design":  # named, so workers > 1 compute in child processes (the default)
        app = create_app(settings)
    else:
        app = create_app(settings, engine=engines[engine]())
    serve_app(app, host="127.0.0.1", port=port)  # as `embank serve`: the objects frozen


def start_server(
    url: str, engine: str, workers: int = 1, poll_interval_s: float = 0.02
) -> tuple[subprocess.Popen, str]:
    import socket

    import httpx

    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    sock.close()
    proc = subprocess.Popen(
        [
            sys.executable,
            __file__,
            "--serve",
            url,
            str(port),
            engine,
            str(workers),
            str(poll_interval_s),
        ],
        stdout=subprocess.DEVNULL,
    )
    base = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        try:
            if httpx.get(base + "/healthz", timeout=1).status_code == 200:
                return proc, base
        except httpx.TransportError:
            time.sleep(0.1)
    proc.kill()
    raise RuntimeError("server did not start")


def site_terrain() -> np.ndarray:
    x = (np.arange(COLS) + 0.5) * RES_M
    y = (np.arange(ROWS) + 0.5) * RES_M
    xx, yy = np.meshgrid(x, y)
    return (450.0 - 0.04 * xx + 0.03 * yy + 0.03 * np.sin(xx / 3.1) * np.cos(yy / 2.3)).astype(
        np.float32
    )


def npy(z: np.ndarray) -> bytes:
    out = io.BytesIO()
    np.save(out, z)
    return out.getvalue()


def upload_latencies(
    base: str, token: str, spec: dict, uploads: int, previews: int = 0
) -> tuple[list[float], dict[str, list[float]]]:
    """Upload -> revision latencies; with previews > 0 also the preview latencies of the
    same design afterwards (a slider moving crest.width_m), per answer (summary, npy, and the
    map JSON of every 4th cell, ?step=4)."""
    import httpx

    site = f"bench-{uuid.uuid4().hex[:6]}"
    frame = {
        "origin_x_m": 0.0,
        "origin_y_m": 0.0,
        "resolution_m": RES_M,
        "rows": ROWS,
        "cols": COLS,
    }
    z = site_terrain()
    with httpx.Client(
        base_url=base, headers={"Authorization": f"Bearer {token}"}, timeout=120
    ) as c:
        c.post("/v1/sites", json={"name": site, "frame": frame}).raise_for_status()
        c.post(
            f"/v1/sites/{site}/surveys", content=npy(z), params={"format": "npy"}
        ).raise_for_status()
        design = c.post(f"/v1/sites/{site}/designs", json={"name": "bench", "spec": spec})
        design.raise_for_status()
        design_id = design.json()["id"]
        latencies = []
        for i in range(uploads):
            body = npy(z - 0.002 * (i + 1))
            started = time.perf_counter()
            c.post(
                f"/v1/sites/{site}/surveys", content=body, params={"format": "npy"}
            ).raise_for_status()
            while True:
                got = c.get(
                    f"/v1/sites/{site}/designs/{design_id}/revisions",
                    params={"after": i + 1, "timeout": 30},
                ).json()
                if got:
                    break
            latencies.append(time.perf_counter() - started)
        preview = {}
        answers = {"summary": {}, "npy": {}, "json, step 4": {"format": "json", "step": 4}}
        for fmt, params in answers.items() if previews else ():
            times = preview[fmt] = []
            for i in range(previews + 1):  # the first one warms the caches
                width = {"value": 0.6 + 0.01 * (i % 10)}
                started = time.perf_counter()
                r = c.post(
                    f"/v1/sites/{site}/designs/{design_id}/preview",
                    json={"overrides": {"crest.width_m": width}},
                    params=params or {"format": fmt},
                )
                r.raise_for_status()
                _ = r.content
                if i:
                    times.append(time.perf_counter() - started)
    return latencies, preview


async def _poll_rate(
    base: str, path: str, headers: dict, expect: int, seconds: float, pollers: int
) -> float:
    """Requests per second of pollers keep-alive connections (a minimal HTTP/1.1 client, so
    the client's own cost stays small next to the server's)."""
    host, port = base.removeprefix("http://").split(":")
    lines = [f"GET {path} HTTP/1.1", f"Host: {host}:{port}"] + [
        f"{k}: {v}" for k, v in headers.items()
    ]
    request = ("\r\n".join(lines) + "\r\n\r\n").encode()
    count = 0
    stop_at = time.perf_counter() + seconds

    async def poller():
        nonlocal count
        reader, writer = await asyncio.open_connection(host, int(port))
        try:
            while time.perf_counter() < stop_at:
                writer.write(request)
                head = await reader.readuntil(b"\r\n\r\n")
                status = int(head.split(b" ", 2)[1])
                assert status == expect, status
                length = 0
                for line in head.split(b"\r\n"):
                    if line.lower().startswith(b"content-length:"):
                        length = int(line.split(b":", 1)[1])
                if length:
                    await reader.readexactly(length)
                count += 1
        finally:
            writer.close()

    started = time.perf_counter()
    await asyncio.gather(*(poller() for _ in range(pollers)))
    return count / (time.perf_counter() - started)


def poll_rates(base: str, token: str, seconds: float, pollers: int = 20) -> tuple[float, float]:
    import httpx

    site = f"poll-{uuid.uuid4().hex[:6]}"
    auth = {"Authorization": f"Bearer {token}"}
    frame = {"origin_x_m": 0.0, "origin_y_m": 0.0, "resolution_m": 1.0, "rows": 10, "cols": 10}
    with httpx.Client(base_url=base, headers=auth, timeout=60) as c:
        c.post("/v1/sites", json={"name": site, "frame": frame}).raise_for_status()
        c.post(
            f"/v1/sites/{site}/surveys",
            content=npy(np.zeros((10, 10), np.float32)),
            params={"format": "npy"},
        )
        design_id = c.post(f"/v1/sites/{site}/designs", json={"name": "p", "spec": {}}).json()["id"]
        path = f"/v1/sites/{site}/designs/{design_id}/revisions/latest"
        etag = c.get(path).headers["etag"]
    polls = asyncio.run(
        _poll_rate(base, path, {**auth, "If-None-Match": etag}, 304, seconds, pollers)
    )
    health = asyncio.run(_poll_rate(base, "/healthz", {}, 200, seconds, pollers))
    return polls, health


def p(values: list[float], q: float) -> float:
    return float(np.percentile(values, q))


def make_databases(
    backends: frozenset[str] = frozenset({"sqlite", "postgres"}),
) -> dict[str, tuple[str, callable]]:
    out = {}
    if "sqlite" in backends:
        tmp = tempfile.mkdtemp(prefix="embank-bench-")
        out["sqlite"] = (
            f"sqlite:///{tmp}/bench.db",
            lambda: shutil.rmtree(tmp, ignore_errors=True),
        )
    if "postgres" not in backends:
        return out
    try:
        import psycopg

        name = f"embank_bench_{uuid.uuid4().hex[:8]}"
        with psycopg.connect(PG_ADMIN_DSN, autocommit=True) as conn:
            conn.execute(f'CREATE DATABASE "{name}"')

        def drop():
            with psycopg.connect(PG_ADMIN_DSN, autocommit=True) as conn:
                conn.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')

        out["postgres"] = (f"postgresql+psycopg://postgres@127.0.0.1:5432/{name}", drop)
    except Exception as exc:  # noqa: BLE001 - report and go on with SQLite
        print(f"postgres: skipped ({exc})")
    return out


def admin_token(url: str) -> str:
    from embank.service.auth import create_token
    from embank.service.storage.db import Database

    db = Database(url)
    db.migrate()
    _, secret = create_token(db, role="admin", sites=["*"])
    db.dispose()
    return secret


# --- the pipeline: parallel workers, an upload beside a slow revision, many watchers -----


def _bench_site(c, name: str, rows: int, cols: int, z: np.ndarray, spec: dict) -> int:
    frame = {"origin_x_m": 0.0, "origin_y_m": 0.0, "resolution_m": RES_M, "rows": rows}
    c.post("/v1/sites", json={"name": name, "frame": {**frame, "cols": cols}}).raise_for_status()
    c.post(f"/v1/sites/{name}/surveys", content=npy(z), params={"format": "npy"}).raise_for_status()
    r = c.post(f"/v1/sites/{name}/designs", json={"name": "bench", "spec": spec})
    r.raise_for_status()
    return r.json()["id"]


def parallel_rates(
    url: str, token: str, *, sites: int, surveys: int, counts=(1, 2, 4), repeats: int = 3
) -> None:
    """Revisions per second of the real design on sites x 1 M cells, for N workers in one
    server (computing in N child processes: service.compute.processes) and N servers of one
    worker each, with the CPU seconds per revision beside it. The jobs are queued with no
    worker running, held, and released in one transaction (a NOTIFY wakes the workers), so
    only the revising counts. Each layout runs `repeats` times, in turn with the others; the
    summary gives the medians and the median of each repeat's ratio to its own 1-worker run
    (this machine is shared: one run of each is not enough to tell 10 % apart)."""
    import httpx
    from sqlalchemy import text

    from embank.design.synthetic import s_curve_spec_doc
    from embank.service.storage.db import Database

    z = site_terrain()
    db = Database(url)
    proc, base = start_server(url, "design", workers=0)
    tag = uuid.uuid4().hex[:6]
    layouts = [(n, layout) for n in counts for layout in ("one-server", "servers")]
    layouts = [(n, layout) for n, layout in layouts if n > 1 or layout == "one-server"]
    figures: dict[tuple[int, str], list[tuple[float, float]]] = {key: [] for key in layouts}
    ratios: dict[tuple[int, str], list[float]] = {key: [] for key in layouts}
    ceilings: list[float] = []  # the machine's own 2-to-1 ratio, per repeat (pure_rate)
    try:
        with httpx.Client(
            base_url=base, headers={"Authorization": f"Bearer {token}"}, timeout=300
        ) as c:
            names = [f"par-{tag}-{i}" for i in range(sites)]
            for name in names:
                _bench_site(c, name, ROWS, COLS, z, s_curve_spec_doc())
            step = 0
            for repeat in range(repeats):
                for n, layout in layouts:
                    for _ in range(surveys):
                        step += 1
                        for name in names:
                            body = npy(z - np.float32(0.002 * step))
                            c.post(
                                f"/v1/sites/{name}/surveys", content=body, params={"format": "npy"}
                            ).raise_for_status()
                    with db.write() as session:
                        session.execute(
                            text("UPDATE jobs SET state = 'held' WHERE state = 'pending'")
                        )
                    rate, cpu_s = _released_rate(url, db, n, layout, sites, sites * (surveys - 1))
                    figures[(n, layout)].append((rate, cpu_s))
                    ratios[(n, layout)].append(rate / figures[(1, "one-server")][repeat][0])
                    print(
                        f"postgres run {repeat + 1}/{repeats}: {n} worker(s) as {layout}: "
                        f"{rate:.2f} revisions/s, {cpu_s:.3f} CPU s per revision (load "
                        f"average {os.getloadavg()[0]:.2f})"
                    )
                one, two = pure_rate(1, surveys * 2), pure_rate(2, surveys * 2)
                ceilings.append(two / one)
                print(
                    f"machine run {repeat + 1}/{repeats}: the pure work of a revision (no "
                    f"service) in 1 / 2 processes at once: {one:.2f} / {two:.2f} revisions/s, "
                    f"ratio {two / one:.2f}x"
                )
        for n, layout in layouts:
            rate = float(np.median([f[0] for f in figures[(n, layout)]]))
            cpu_s = float(np.median([f[1] for f in figures[(n, layout)]]))
            ratio = "" if n == 1 else f", ratio to 1 worker {np.median(ratios[(n, layout)]):.2f}x"
            print(
                f"postgres design {sites} sites x {ROWS * COLS:,} cells, {n} worker(s) as "
                f"{layout}: median {rate:.2f} revisions/s, {cpu_s:.3f} CPU s per revision "
                f"(server processes and their compute children){ratio} "
                f"(median of {repeats}; ratios per run: "
                f"{', '.join(f'{r:.2f}' for r in ratios[(n, layout)])})"
            )
        print(
            f"machine: the pure work of a revision in 2 processes at once against 1: median "
            f"{np.median(ceilings):.2f}x (runs {', '.join(f'{r:.2f}' for r in ceilings)}): "
            f"what two workers could reach here at best"
        )
    finally:
        proc.terminate()
        proc.wait(timeout=30)
        db.dispose()


def pure_work(revisions: int) -> None:
    """A revision's CPU work (service.pipeline.revision_work.work_here: the real S-curve compute, its
    stored form, progress and checks) `revisions` times on the bench terrain, with no
    service: after one warm revision it says "ready", waits for a line on stdin, works, and
    says "done". The machine's own ceiling for the parallel layouts (pure_rate)."""
    from embank.design.synthetic import s_curve_spec_doc
    from embank.service.pipeline.engine import DesignPackageEngine
    from embank.service.pipeline.revision_work import work_here
    from embank.terrain.elevation_map import ElevationMap
    from embank.terrain.frame import MapFrame

    z = site_terrain()
    frame = MapFrame(0.0, 0.0, RES_M, ROWS, COLS)
    original = ElevationMap(frame, z)
    currents = [ElevationMap(frame, z - np.float32(0.002 * (k + 1))) for k in range(revisions + 1)]
    engine, spec = DesignPackageEngine(), s_curve_spec_doc()
    work_here(engine, spec, original, currents[-1])
    print("ready", flush=True)
    sys.stdin.readline()
    for current in currents[:-1]:
        work_here(engine, spec, original, current)
    print("done", flush=True)


def pure_rate(processes: int, revisions: int) -> float:
    """Revisions per second of `processes` pure_work processes at once, `revisions` each,
    from the moment all are warm until the last is done."""
    procs = [
        subprocess.Popen(
            [sys.executable, __file__, "--pure", str(revisions)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        for _ in range(processes)
    ]
    try:
        for proc in procs:
            if proc.stdout.readline().strip() != "ready":
                raise RuntimeError("a pure_work process did not start")
        started = time.perf_counter()
        for proc in procs:
            proc.stdin.write("go\n")
            proc.stdin.flush()
        for proc in procs:
            if proc.stdout.readline().strip() != "done":
                raise RuntimeError("a pure_work process did not finish")
        return processes * revisions / (time.perf_counter() - started)
    finally:
        for proc in procs:
            proc.wait(timeout=60)


def _released_rate(url: str, db, n: int, layout: str, warm: int, jobs: int) -> tuple[float, float]:
    """(revisions per second, CPU seconds per revision) of the held jobs after the first
    `warm` (one per design: the servers' imports, compute processes and section models
    warm up on them, outside the figures)."""
    from sqlalchemy import text

    servers = (
        [start_server(url, "design", workers=n)]
        if layout == "one-server"
        else [start_server(url, "design", workers=1) for _ in range(n)]
    )
    try:
        _release(db, "id IN (SELECT min(id) FROM jobs WHERE state = 'held' GROUP BY design_id)")
        _wait_jobs(db, servers)
        cpu0 = sum(_tree_cpu_s(proc.pid) for proc, _ in servers)
        own0 = sum(_cpu_s(proc.pid) for proc, _ in servers)
        started_s = time.time()
        _release(db, "true")
        _wait_jobs(db, servers, every_s=RATE_POLL_S)
        rate = jobs / (_last_finish_s(db, started_s) - started_s)
        cpu_s = (sum(_tree_cpu_s(proc.pid) for proc, _ in servers) - cpu0) / jobs
        own_s = (sum(_cpu_s(proc.pid) for proc, _ in servers) - own0) / jobs
        print(f"  of which the server processes themselves {own_s:.3f} CPU s per revision")
        with db.read() as session:
            failed = session.execute(
                text("SELECT count(*), max(error) FROM jobs WHERE state = 'failed'")
            ).one()
        if failed[0]:
            print(f"  {failed[0]} failed job(s) so far, e.g. {failed[1]}")
        return rate, cpu_s
    finally:
        for proc, _ in servers:
            proc.terminate()
            proc.wait(timeout=30)


def _release(db, where: str) -> None:
    from sqlalchemy import text

    with db.write() as session:
        session.execute(text(f"UPDATE jobs SET state = 'pending' WHERE state = 'held' AND {where}"))
        session.execute(text("SELECT pg_notify('embank_jobs', 'bench')"))


# How often _released_rate looks whether the jobs are done. The rate is timed by the jobs'
# own finish times (_last_finish_s), so a slow poll costs no precision; a fast one takes
# this bench process's CPU from the two cores the workers share, which the one-worker
# layouts can spare and the two-worker ones cannot.
RATE_POLL_S = 0.25


def _last_finish_s(db, since_s: float) -> float:
    """Seconds since the epoch of the last job finished since since_s (the servers stamp
    finished_at in UTC, on this machine's clock)."""
    from datetime import UTC, datetime

    from sqlalchemy import text

    from embank.service.pipeline.jobs import aware

    since = datetime.fromtimestamp(since_s, UTC)
    with db.read() as session:
        last = session.execute(
            text("SELECT max(finished_at) FROM jobs WHERE finished_at >= :since"),
            {"since": since},
        ).scalar_one()
    return aware(last).timestamp()


def _wait_jobs(db, servers, every_s: float = 0.02) -> None:
    from sqlalchemy import text

    while True:
        for proc, _ in servers:
            if proc.poll() is not None:
                raise RuntimeError(f"a bench server exited ({proc.returncode}) with jobs left")
        with db.read() as session:
            left = session.execute(
                text("SELECT count(*) FROM jobs WHERE state IN ('pending', 'running')")
            ).scalar_one()
        if left == 0:
            return
        time.sleep(every_s)


def _tree_cpu_s(pid: int) -> float:
    """CPU seconds of a process and its live descendants (Linux /proc)."""
    total = _cpu_s(pid)
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            children = (task / "children").read_text().split()
        except (FileNotFoundError, ProcessLookupError):  # a thread that ended meanwhile
            continue
        total += sum(_tree_cpu_s(int(child)) for child in children)
    return total


def other_site_latency(url: str, token: str, *, uploads: int, slow_s: float) -> None:
    """SQLite: upload latency on site B, idle and while site A computes a slow revision."""
    import httpx

    proc, base = start_server(url, "sleepy", workers=1)
    z = site_terrain()
    tag = uuid.uuid4().hex[:6]
    auth = {"Authorization": f"Bearer {token}"}
    try:
        with httpx.Client(base_url=base, headers=auth, timeout=120) as c:
            a, b = f"slow-{tag}", f"fast-{tag}"
            _bench_site(c, a, ROWS, COLS, z, {"sleep_s": slow_s})
            _bench_site(c, b, ROWS, COLS, z, {})

            def b_upload(i: int) -> float:
                body = npy(z - np.float32(0.001 * i))
                t0 = time.perf_counter()
                c.post(
                    f"/v1/sites/{b}/surveys", content=body, params={"format": "npy"}
                ).raise_for_status()
                return time.perf_counter() - t0

            idle = [b_upload(i) for i in range(1, uploads + 1)]
            busy = []
            for i in range(uploads):
                jobs_url = _slow_revision_running(c, a, z, i)
                busy.append(b_upload(uploads + i + 1))
                still = c.get(jobs_url).json()[0]["state"] == "running"
                if not still:
                    print("  (the slow revision ended before the upload did)")
                while c.get(jobs_url).json()[0]["state"] == "running":
                    time.sleep(0.05)
        print(
            f"sqlite   upload on site B ({ROWS * COLS:,} cells) idle: p50 {p(idle, 50):.3f} s "
            f"p95 {p(idle, 95):.3f} s; while site A computes a {slow_s:g} s revision: "
            f"p50 {p(busy, 50):.3f} s p95 {p(busy, 95):.3f} s (p95 ratio {p(busy, 95) / p(idle, 95):.2f})"
        )
    finally:
        proc.terminate()
        proc.wait(timeout=60)


def _slow_revision_running(c, site: str, z, i: int) -> str:
    """Post a survey to the slow site and wait until its revision computes; its jobs URL."""
    body = npy(z + np.float32(0.001 * (i + 1)))
    r = c.post(f"/v1/sites/{site}/surveys", content=body, params={"format": "npy"})
    r.raise_for_status()
    jobs_url = f"/v1/sites/{site}/surveys/{r.json()['id']}/jobs"
    deadline = time.monotonic() + 60
    while c.get(jobs_url).json()[0]["state"] != "running":
        if time.monotonic() > deadline:
            raise RuntimeError("the slow revision did not start")
        time.sleep(0.01)
    return jobs_url


def _cpu_s(pid: int, *, main_thread: bool = False) -> float:
    """User + system CPU seconds of a process, or of its main thread (Linux /proc)."""
    stat = Path(f"/proc/{pid}/task/{pid}/stat" if main_thread else f"/proc/{pid}/stat")
    fields = stat.read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


async def _watch(base: str, token: str, site: str, design_id: int, sse_n: int, polls_n: int):
    """The watchers, in their own process (``--watch``), as they would be on other machines:
    their reading does not delay the uploads' client. Prints ``connected <seconds until every
    SSE stream's first byte>``, then ``ready`` once the long-polls wait too; on ``stop`` (a
    line on stdin) prints the JSON of {survey id: [perf_counter at each stream's revision
    event]} (perf_counter is CLOCK_MONOTONIC: one clock for the processes of this machine)."""
    import json
    import re

    host, port = base.removeprefix("http://").split(":")
    auth = f"Authorization: Bearer {token}"
    seen: dict[int, list[float]] = {}
    first_bytes: list[float] = []
    pattern = re.compile(rb'event: revision\ndata: \{[^\n]*"survey_id": (\d+)')

    async def sse(connect_at: float):
        reader, writer = await asyncio.open_connection(host, int(port))
        writer.write(
            f"GET /v1/sites/{site}/events HTTP/1.1\r\nHost: {host}\r\n{auth}\r\n\r\n".encode()
        )
        buf = await reader.readuntil(b"retry: 2000")
        first_bytes.append(time.perf_counter() - connect_at)
        mine: set[int] = set()
        try:
            while True:
                chunk = await reader.read(65536)
                if not chunk:
                    return
                buf = buf[-4096:] + chunk
                for m in pattern.finditer(buf):
                    survey_id = int(m.group(1))
                    if survey_id not in mine:
                        mine.add(survey_id)
                        seen.setdefault(survey_id, []).append(time.perf_counter())
        finally:
            writer.close()

    async def long_poll():
        reader, writer = await asyncio.open_connection(host, int(port))
        after = 1
        try:
            while True:
                path = f"/v1/sites/{site}/designs/{design_id}/revisions?after={after}&timeout=30"
                writer.write(f"GET {path} HTTP/1.1\r\nHost: {host}\r\n{auth}\r\n\r\n".encode())
                head = await reader.readuntil(b"\r\n\r\n")
                length = int(re.search(rb"content-length: (\d+)", head.lower()).group(1))
                body = await reader.readexactly(length)
                numbers = [int(n) for n in re.findall(rb'"number":(\d+)', body)]
                after = max([after, *numbers])
        finally:
            writer.close()

    connect_at = time.perf_counter()
    streams = [asyncio.create_task(sse(connect_at)) for _ in range(sse_n)]
    while len(first_bytes) < sse_n:
        await asyncio.sleep(0.01)
    print(f"connected {max(first_bytes)}", flush=True)
    polls = [asyncio.create_task(long_poll()) for _ in range(polls_n)]
    await asyncio.sleep(1.0)
    print("ready", flush=True)
    await asyncio.get_running_loop().run_in_executor(None, sys.stdin.readline)
    for task in streams + polls:
        task.cancel()
    await asyncio.gather(*streams, *polls, return_exceptions=True)
    print(json.dumps(seen), flush=True)


async def _watchers(base: str, token: str, site: str, design_id: int, args) -> None:
    import json

    import httpx

    small = np.zeros((100, 100), np.float32)

    async def uploads(client, n: int) -> tuple[list[float], dict[int, float], tuple[float, float]]:
        """n uploads 0.2 s apart and 2 s to deliver the last one's events: (latencies, upload
        start by survey id, the server's CPU s per upload over that window: the process's and
        its event loop's, the main thread under uvicorn)."""
        latencies, started = [], {}
        cpu0 = _cpu_s(args.server_pid), _cpu_s(args.server_pid, main_thread=True)
        for i in range(n):
            t0 = time.perf_counter()
            r = await client.post(
                f"/v1/sites/{site}/surveys",
                content=npy(small + np.float32(0.001 * (i + 1))),
                params={"format": "npy"},
            )
            r.raise_for_status()
            latencies.append(time.perf_counter() - t0)
            started[r.json()["id"]] = t0
            await asyncio.sleep(0.2)
        await asyncio.sleep(2.0)
        cpu1 = _cpu_s(args.server_pid), _cpu_s(args.server_pid, main_thread=True)
        return latencies, started, ((cpu1[0] - cpu0[0]) / n, (cpu1[1] - cpu0[1]) / n)

    async with httpx.AsyncClient(
        base_url=base, headers={"Authorization": f"Bearer {token}"}, timeout=60
    ) as client:
        rounds = []
        for r in range(args.watch_rounds):
            alone, _, alone_cpu_s = await uploads(client, args.watch_uploads)
            if r == 0:
                cpu0, t0 = _cpu_s(args.server_pid), time.perf_counter()
                await asyncio.sleep(args.idle_s)
                quiet_cpu = (_cpu_s(args.server_pid) - cpu0) / (time.perf_counter() - t0)
            watch = await asyncio.create_subprocess_exec(
                sys.executable,
                __file__,
                "--watch",
                base,
                token,
                site,
                str(design_id),
                str(args.sse),
                str(args.long_polls),
                stdin=asyncio.subprocess.PIPE,
                stdout=asyncio.subprocess.PIPE,
            )
            try:
                burst_s = float((await watch.stdout.readline()).split()[1])
                assert (await watch.stdout.readline()).strip() == b"ready"
                if r == 0:
                    cpu0, t0 = _cpu_s(args.server_pid), time.perf_counter()
                    await asyncio.sleep(args.idle_s)
                    idle_cpu = (_cpu_s(args.server_pid) - cpu0) / (time.perf_counter() - t0)
                watched, started, watched_cpu_s = await uploads(client, args.watch_uploads)
                out, _ = await watch.communicate(b"stop\n")
                seen = {int(k): v for k, v in json.loads(out).items()}
            finally:
                if watch.returncode is None:
                    watch.kill()
                await watch.wait()
            lags = [t - started[sid] for sid, ts in seen.items() if sid in started for t in ts]
            rounds.append((alone, watched, lags, burst_s, alone_cpu_s, watched_cpu_s))
            print(
                f"{args.backend:8s} round {r + 1}/{args.watch_rounds}: upload p95 with none "
                f"{p(alone, 95):.3f} s, with watchers {p(watched, 95):.3f} s (ratio "
                f"{p(watched, 95) / p(alone, 95):.2f}); event p95 {p(lags, 95):.3f} s "
                f"({len(lags)} of {args.sse * len(started)} deliveries); connects {burst_s:.3f} s"
            )

    def median(values) -> float:
        return float(np.median(values))

    ratios = [p(w, 95) / p(a, 95) for a, w, *_ in rounds]
    print(
        f"{args.backend:8s} watchers {args.sse} SSE + {args.long_polls} long-poll (in their own "
        f"process): {args.sse} connects all served in {median([x[3] for x in rounds]):.3f} s "
        f"(median of {len(rounds)} rounds); idle server {idle_cpu:.1%} CPU of one core with "
        f"them, {quiet_cpu:.1%} without (over {args.idle_s:g} s each)"
    )
    print(
        f"{args.backend:8s} upload (100 x 100), medians of {len(rounds)} rounds of "
        f"{args.watch_uploads}: p50/p95 with none {median([p(x[0], 50) for x in rounds]):.3f}/"
        f"{median([p(x[0], 95) for x in rounds]):.3f} s, with watchers "
        f"{median([p(x[1], 50) for x in rounds]):.3f}/{median([p(x[1], 95) for x in rounds]):.3f} s "
        f"(p95 ratio {median(ratios):.2f}, per round {', '.join(f'{r:.2f}' for r in ratios)}); "
        f"upload -> revision event p50 {median([p(x[2], 50) for x in rounds]):.3f} s p95 "
        f"{median([p(x[2], 95) for x in rounds]):.3f} s"
    )
    for what, k in (("process", 0), ("event loop", 1)):
        alone_s = median([x[4][k] for x in rounds])
        watched_s = median([x[5][k] for x in rounds])
        print(
            f"{args.backend:8s} server {what} CPU per upload (3 events: survey, revision, "
            f"progress) {alone_s * 1000:.1f} ms without watchers, {watched_s * 1000:.1f} ms with "
            f"them: the watchers cost {(watched_s - alone_s) * 1000:.1f} ms per upload "
            f"(load {os.getloadavg()[0]:.1f})"
        )


def watcher_figures(backend: str, url: str, token: str, args) -> None:
    import httpx

    from embank.service.settings import Settings

    default_poll_s = Settings.model_fields["poll_interval_s"].default
    # The default SQLite poll (Settings.poll_interval_s, 0.1 s), not the 0.02 s of the other
    # sections: a local commit wakes the poller at once, the period only bounds how late
    # events of other processes arrive, and the bench runs one server process.
    proc, base = start_server(url, "flat", workers=1, poll_interval_s=default_poll_s)
    tag = uuid.uuid4().hex[:6]
    try:
        with httpx.Client(
            base_url=base, headers={"Authorization": f"Bearer {token}"}, timeout=60
        ) as c:
            site = f"watch-{tag}"
            frame = {"origin_x_m": 0.0, "origin_y_m": 0.0, "resolution_m": 1.0, "rows": 100}
            c.post(
                "/v1/sites", json={"name": site, "frame": {**frame, "cols": 100}}
            ).raise_for_status()
            c.post(
                f"/v1/sites/{site}/surveys",
                content=npy(np.zeros((100, 100), np.float32)),
                params={"format": "npy"},
            ).raise_for_status()
            design_id = c.post(f"/v1/sites/{site}/designs", json={"name": "w", "spec": {}}).json()[
                "id"
            ]
        args.backend, args.server_pid = backend, proc.pid
        asyncio.run(_watchers(base, token, site, design_id, args))
    finally:
        proc.terminate()
        proc.wait(timeout=60)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--uploads", type=int, default=20)
    parser.add_argument("--design-uploads", type=int, default=20)
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument(
        "--previews", type=int, default=20, help="previews after the design uploads"
    )
    parser.add_argument(
        "--sections",
        default="uploads,parallel,other-site,watchers",
        help="comma-separated: uploads, parallel, other-site, watchers, critical",
    )
    parser.add_argument("--rounds", type=int, default=3, help="rounds of the critical section")
    parser.add_argument("--critical-uploads", type=int, default=10, help="uploads per round")
    parser.add_argument("--parallel-sites", type=int, default=4)
    parser.add_argument(
        "--parallel-surveys", type=int, default=6, help="per site and round; the first warms up"
    )
    parser.add_argument("--parallel-workers", default="1,2,4", help="worker counts, from 1")
    parser.add_argument(
        "--parallel-repeats", type=int, default=3, help="runs of each layout, in turn"
    )
    parser.add_argument("--other-uploads", type=int, default=8)
    parser.add_argument("--slow-s", type=float, default=5.0)
    parser.add_argument("--sse", type=int, default=200)
    parser.add_argument("--long-polls", type=int, default=100)
    parser.add_argument("--watch-uploads", type=int, default=20, help="per round and case")
    parser.add_argument(
        "--watch-rounds", type=int, default=5, help="rounds of uploads without, then with watchers"
    )
    parser.add_argument("--idle-s", type=float, default=10.0)
    parser.add_argument(
        "--backends", default="sqlite,postgres", help="comma-separated: sqlite, postgres"
    )
    args = parser.parse_args()
    sections = set(args.sections.split(","))
    print(
        f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}; "
        f"survey {ROWS} x {COLS} = {ROWS * COLS:,} cells (NPY upload)"
    )
    for backend, (url, drop) in make_databases(frozenset(args.backends.split(","))).items():
        try:
            token = admin_token(url)
            if "uploads" in sections:
                upload_figures(backend, url, token, args)
            if "critical" in sections:
                critical_figures(backend, url, token, args)
            if "parallel" in sections and backend == "postgres":
                parallel_rates(
                    url,
                    token,
                    sites=args.parallel_sites,
                    surveys=args.parallel_surveys,
                    counts=tuple(int(n) for n in args.parallel_workers.split(",")),
                    repeats=args.parallel_repeats,
                )
            if "other-site" in sections and backend == "sqlite":
                other_site_latency(url, token, uploads=args.other_uploads, slow_s=args.slow_s)
            if "watchers" in sections:
                watcher_figures(backend, url, token, args)
        finally:
            drop()
    print(f"load average at the end {os.getloadavg()[0]:.2f}")


NOISE_M = 0.005  # the noisy survey's standard deviation (drone surveys have some mm)


def critical_latencies(
    base: str, token: str, spec: dict, uploads: int, *, noise_m: float, checks: bool
) -> tuple[list[float], list[float]]:
    """(upload -> revision, upload -> its checks stored) [s] of `uploads` uploads in turn on a
    new site; each survey lowered 2 mm more, with fresh noise_m of noise; checks: wait for them
    (the summary's checks state leaves pending) before the next upload."""
    import httpx

    site = f"crit-{uuid.uuid4().hex[:6]}"
    rng = np.random.default_rng(26)
    z = site_terrain()

    def survey(k: int) -> bytes:
        noise = rng.normal(0.0, noise_m, z.shape) if noise_m else 0.0
        return npy((z - 0.002 * k + noise).astype(np.float32))

    revised, checked = [], []
    with httpx.Client(
        base_url=base, headers={"Authorization": f"Bearer {token}"}, timeout=120
    ) as c:
        design_id = _bench_site(c, site, ROWS, COLS, z, spec)
        designs = f"/v1/sites/{site}/designs/{design_id}"
        for i in range(uploads):
            body = survey(i + 1)
            started = time.perf_counter()
            c.post(
                f"/v1/sites/{site}/surveys", content=body, params={"format": "npy"}
            ).raise_for_status()
            while not (
                got := c.get(f"{designs}/revisions", params={"after": i + 1, "timeout": 30}).json()
            ):
                pass
            revised.append(time.perf_counter() - started)
            while checks and (got[0].get("checks") or {}).get("state", "pending") == "pending":
                time.sleep(0.005)
                got = [c.get(f"{designs}/revisions/{got[0]['number']}").json()]
            if checks:
                checked.append(time.perf_counter() - started)
    return revised, checked


def critical_figures(backend: str, url: str, token: str, args) -> None:
    """The critical path of a revision: its map first, its checks after (issue 26)."""
    from embank.design.synthetic import s_curve_spec_doc

    for engine in ("flat", "design"):
        proc, base = start_server(url, engine)
        try:
            spec = {} if engine == "flat" else s_curve_spec_doc()
            for noise_m in (0.0, NOISE_M):
                rounds = [
                    critical_latencies(
                        base,
                        token,
                        spec,
                        args.critical_uploads,
                        noise_m=noise_m,
                        checks=engine == "design",
                    )
                    for _ in range(args.rounds)
                ]

                def median_of(q: float, k: int, rounds=rounds) -> float:
                    return float(np.median([p(r[k], q) for r in rounds]))

                checks = (
                    f"; upload->checks stored p50 {median_of(50, 1):.3f} s p95 "
                    f"{median_of(95, 1):.3f} s"
                    if engine == "design"
                    else ""
                )
                per_round = ", ".join(f"{p(r[0], 95):.3f}" for r in rounds)
                print(
                    f"{backend:8s} {engine:6s} survey noise {noise_m * 1000:g} mm: "
                    f"upload->revision p50 {median_of(50, 0):.3f} s p95 {median_of(95, 0):.3f} s"
                    f"{checks} (median of {args.rounds} rounds of {args.critical_uploads}; "
                    f"revision p95 per round {per_round}; load {os.getloadavg()[0]:.1f})"
                )
        finally:
            proc.terminate()
            proc.wait(timeout=30)


def upload_figures(backend: str, url: str, token: str, args) -> None:
    from embank.design.synthetic import s_curve_spec_doc

    flat_p50 = None
    for engine, uploads in (("flat", args.uploads), ("design", args.design_uploads)):
        if uploads <= 0:
            continue
        proc, base = start_server(url, engine)
        try:
            spec = {} if engine == "flat" else s_curve_spec_doc()
            previews = 0 if engine == "flat" else args.previews
            lat, preview = upload_latencies(base, token, spec, uploads, previews)
            print(
                f"{backend:8s} {engine:6s} upload->revision over {uploads}: "
                f"p50 {p(lat, 50):.3f} s  p95 {p(lat, 95):.3f} s  (median {statistics.median(lat):.3f} s)"
            )
            if engine == "flat":
                flat_p50 = p(lat, 50)
                polls, health = poll_rates(base, token, args.seconds)
                print(
                    f"{backend:8s} 304 polls/s with 20 pollers: {polls:.0f}  "
                    f"(/healthz baseline {health:.0f}/s, ratio {polls / health:.2f})"
                )
            elif flat_p50:
                print(f"{backend:8s} design/flat p50 ratio: {p(lat, 50) / flat_p50:.2f}")
            for fmt, times in preview.items():
                median = statistics.median(times)
                print(
                    f"{backend:8s} preview ({fmt}) over {len(times)}: median "
                    f"{median:.3f} s  p95 {p(times, 95):.3f} s  (full revision p50 "
                    f"{p(lat, 50):.3f} s, same run: ratio {p(lat, 50) / median:.1f}x; "
                    f"load {os.getloadavg()[0]:.1f})"
                )
        finally:
            proc.terminate()
            proc.wait(timeout=30)


if __name__ == "__main__":
    if len(sys.argv) == 7 and sys.argv[1] == "--serve":
        serve(sys.argv[2], int(sys.argv[3]), sys.argv[4], int(sys.argv[5]), float(sys.argv[6]))
    elif len(sys.argv) == 3 and sys.argv[1] == "--pure":
        pure_work(int(sys.argv[2]))
    elif len(sys.argv) == 8 and sys.argv[1] == "--watch":
        base, token, site, design, sse_n, polls_n = sys.argv[2:]
        asyncio.run(_watch(base, token, site, int(design), int(sse_n), int(polls_n)))
    else:
        main()
