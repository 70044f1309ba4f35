"""Load benchmark with back-pressure (issue 27, item 7): uploaders and watchers at once on a
real ``embank serve``, on SQLite and on a fresh PostgreSQL database.

For each database it starts ``embank serve`` (a subprocess, its default settings), makes the
synthetic S-curve site (design.synthetic.sloping_site, examples/s-curve.json), then:

* the baseline: one uploader, no watchers, for ``--baseline-s``;
* the load: ``--uploaders`` threads for ``--duration-s``, each uploading surveys of the site's
  size as NPY with an Idempotency-Key, and honouring 503 + Retry-After (the same key again
  after the wait); beside them ``--sse`` SSE streams of the site's events and ``--long-polls``
  long-polls of its design's revisions, in their own process (``--watch``) so their reading
  does not slow the uploaders' client; then the backlog drains with the watchers connected.

It prints per database: uploads acknowledged (201), refused (503) and their Retry-After,
upload p50/p95 (and the p95 ratio against the baseline), upload -> revision stored (from
the revisions' created_at) and upload -> revision event (the SSE streams), the job backlog
over time (``/readyz``), the server's RSS (VmRSS idle and at the end, VmHWM for the peak),
the watchers still connected and the events they got. Then PASS or FAIL for: the backlog
stayed bounded, nothing acknowledged was lost (every acknowledged survey is listed by the
API and its jobs ended), no 5xx (a 503 with Retry-After to an upload is back-pressure, not
an error). The machine may be shared: the load average is printed with the figures.

Run: ``.venv/bin/python bench/load.py [--duration-s 60] [--uploaders 8] [--sse 200]
[--long-polls 100] [--baseline-s 15] [--databases sqlite,postgres]``.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import io
import json
import os
import resource
import socket
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from collections import Counter
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path

import httpx
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
SPEC_PATH = ROOT / "examples" / "s-curve.json"
SITE = "load"
BODIES = 16  # distinct survey bodies the uploaders take in turn
SSE_RETRY_S = 2.0  # the stream's own "retry: 2000": a dropped stream reconnects after it


@dataclass(frozen=True)
class Ack:
    """An acknowledged upload: its survey, and when its answered attempt started."""

    survey_id: int
    started_wall_s: float  # time.time(), to compare with the server's created_at
    started_mono_s: float  # time.perf_counter() (CLOCK_MONOTONIC: the watchers' clock too)
    latency_s: float
    replayed: bool


@dataclass
class Tally:
    """What one or more uploaders saw."""

    acks: list[Ack] = field(default_factory=list)
    statuses: Counter = field(default_factory=Counter)
    retry_after_s: list[float] = field(default_factory=list)
    bare_503: int = 0  # 503s to uploads with no Retry-After
    errors: Counter = field(default_factory=Counter)

    def add(self, other: Tally) -> None:
        self.acks += other.acks
        self.statuses.update(other.statuses)
        self.retry_after_s += other.retry_after_s
        self.bare_503 += other.bare_503
        self.errors.update(other.errors)


def pct(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else float("nan")


def status_kib(pid: int, key: str) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(key + ":"):
            return int(line.split()[1])
    return 0


class Server:
    """``embank serve`` on a free loopback port, in its own process; its log in tmp."""

    def __init__(self, db_url: str, tmp: Path, env: dict[str, str]):
        sock = socket.socket()
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
        sock.close()
        self.log_path = tmp / "serve.log"
        self._log = open(self.log_path, "wb")  # noqa: SIM115 - closed in stop()
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "embank", "serve", "--db", db_url, "--port", str(port)],
            env={**os.environ, "EMBANK_LOG_LEVEL": "WARNING", **env},
            stdout=self._log,
            stderr=subprocess.STDOUT,
        )
        self.url = f"http://127.0.0.1:{port}"
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and self.proc.poll() is None:
            with contextlib.suppress(httpx.TransportError):
                if httpx.get(self.url + "/healthz", timeout=2).status_code == 200:
                    return
            time.sleep(0.1)
        self.stop()
        raise RuntimeError(f"embank serve did not start: {self.log_path.read_text()[-2000:]}")

    def rss_mib(self) -> float:
        return status_kib(self.proc.pid, "VmRSS") / 1024

    def peak_mib(self) -> float:
        return status_kib(self.proc.pid, "VmHWM") / 1024

    def reset_peak(self) -> None:
        Path(f"/proc/{self.proc.pid}/clear_refs").write_text("5")

    def error_lines(self) -> list[str]:
        text = self.log_path.read_text(errors="replace")
        return [line for line in text.splitlines() if "Error" in line or "Traceback" in line]

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)
        self._log.close()


def admin_token(db_url: str) -> str:
    """An admin token of the migrated database (what ``embank token create`` makes)."""
    from embank.service.auth import create_token
    from embank.service.storage.db import Database

    db = Database(db_url)
    try:
        db.migrate()
        return create_token(db, role="admin", sites=["*"], label="bench/load.py")[1]
    finally:
        db.dispose()


def survey_bodies() -> tuple[dict, list[bytes]]:
    """The synthetic site's frame (wire form) and BODIES NPY surveys of its size, each a
    few mm lower than the last (plausible against the state)."""
    from embank.design.synthetic import sloping_site

    site = sloping_site()
    f = site.frame
    frame = {
        "origin_x_m": f.origin_x_m,
        "origin_y_m": f.origin_y_m,
        "resolution_m": f.resolution_m,
        "rows": f.rows,
        "cols": f.cols,
    }
    z = site.z_m.astype(np.float32)
    bodies = []
    for k in range(BODIES + 1):
        out = io.BytesIO()
        np.save(out, z - np.float32(0.001 * k))
        bodies.append(out.getvalue())
    return frame, bodies


def retry_after_s(value: str | None) -> float | None:
    """Retry-After in seconds (delta-seconds; an HTTP date counts as 1 s), None if absent."""
    if value is None:
        return None
    try:
        return max(0.0, float(value))
    except ValueError:
        return 1.0


class Uploader(threading.Thread):
    """Uploads until stop_at; each upload is retried with its key after a 503's Retry-After
    or a transport error, and given up on any other answer."""

    def __init__(self, base: str, token: str, bodies: list[bytes], stop_at: float, first: int):
        super().__init__(daemon=True)
        self.base, self.token, self.bodies = base, token, bodies
        self.stop_at, self.next_body = stop_at, first
        self.tally = Tally()

    def run(self) -> None:
        auth = {"Authorization": f"Bearer {self.token}"}
        with httpx.Client(base_url=self.base, headers=auth, timeout=120) as c:
            while time.perf_counter() < self.stop_at:
                body = self.bodies[self.next_body % len(self.bodies)]
                self.next_body += 1
                self._upload(c, body, uuid.uuid4().hex)

    def _upload(self, c: httpx.Client, body: bytes, key: str) -> None:
        while True:
            wall, mono = time.time(), time.perf_counter()
            try:
                r = c.post(
                    f"/v1/sites/{SITE}/surveys",
                    content=body,
                    params={"format": "npy"},
                    headers={"Idempotency-Key": key},
                )
            except httpx.TransportError as exc:
                self.tally.errors[type(exc).__name__] += 1
                wait_s = 1.0
            else:
                self.tally.statuses[r.status_code] += 1
                if r.status_code in (200, 201):
                    latency_s = time.perf_counter() - mono
                    sid = r.json()["id"]
                    self.tally.acks.append(Ack(sid, wall, mono, latency_s, r.status_code == 200))
                    return
                if r.status_code != 503:
                    return
                wait_s = retry_after_s(r.headers.get("retry-after"))
                if wait_s is None:
                    self.tally.bare_503 += 1
                    wait_s = 1.0
                else:
                    self.tally.retry_after_s.append(wait_s)
            if time.perf_counter() + wait_s > self.stop_at:
                return
            time.sleep(wait_s)


def upload_for(base: str, token: str, bodies: list[bytes], uploaders: int, seconds: float):
    stop_at = time.perf_counter() + seconds
    threads = [
        Uploader(base, token, bodies, stop_at, first=i * BODIES // uploaders)
        for i in range(uploaders)
    ]
    for t in threads:
        t.start()
    tally = Tally()
    for t in threads:
        t.join()
        tally.add(t.tally)
    return tally


class Sampler(threading.Thread):
    """Every period_s: the job backlog (/readyz's pending) and the server's VmRSS."""

    def __init__(self, server: Server, period_s: float):
        super().__init__(daemon=True)
        self.server, self.period_s = server, period_s
        self.samples: list[tuple[float, int, float]] = []  # (s since start, pending, MiB)
        self.failures: Counter = Counter()
        self._halt = threading.Event()
        self.t0 = time.perf_counter()

    def run(self) -> None:
        with httpx.Client(base_url=self.server.url, timeout=30) as c:
            while not self._halt.wait(self.period_s):
                pending = backlog(c, self.failures)
                if pending is not None:
                    t = time.perf_counter() - self.t0
                    self.samples.append((t, pending, self.server.rss_mib()))

    def stop(self) -> None:
        self._halt.set()
        self.join()


def backlog(c: httpx.Client, failures: Counter) -> int | None:
    """The unfinished jobs /readyz counts (it answers 503 past its own limit, with the count)."""
    try:
        r = c.get("/readyz")
        return int(r.json()["checks"]["jobs"]["pending"])
    except (httpx.HTTPError, KeyError, ValueError) as exc:
        failures[type(exc).__name__] += 1
        return None


def drain(base: str, timeout_s: float) -> float | None:
    """Seconds until no job is unfinished, None if some still are after timeout_s."""
    t0 = time.perf_counter()
    failures: Counter = Counter()
    with httpx.Client(base_url=base, timeout=30) as c:
        while time.perf_counter() - t0 < timeout_s:
            if backlog(c, failures) == 0:
                return time.perf_counter() - t0
            time.sleep(0.2)
    return None


# --- the watchers, in their own process ---------------------------------------------------


class WatchTally:
    def __init__(self) -> None:
        self.sse_open = 0
        self.sse_drops = 0
        self.sse_events = 0
        self.arrivals: dict[int, list[float]] = {}  # survey id -> each stream's revision event
        self.polls_ok: set[int] = set()  # long-polls whose last request was answered 200
        self.poll_revisions = 0
        self.poll_answers = 0
        self.poll_failures: list[tuple[float, float]] = []  # (idle before, waited) s
        self.statuses: Counter = Counter()
        self.errors: Counter = Counter()
        self.error_samples: list[str] = []

    def note(self, exc: Exception) -> None:
        """Keep the first few errors whole, with what caused them."""
        if len(self.error_samples) < 3:
            self.error_samples.append(f"{exc!r} from {exc.__cause__ or exc.__context__!r}")


async def _sse(client: httpx.AsyncClient, tally: WatchTally) -> None:
    """One EventSource: reads the site's events, reconnects with Last-Event-ID after a drop."""
    last_id, mine = None, set()
    while True:
        headers = {"Last-Event-ID": last_id} if last_id else {}
        try:
            async with client.stream("GET", f"/v1/sites/{SITE}/events", headers=headers) as r:
                tally.statuses[r.status_code] += 1
                if r.status_code == 200:
                    tally.sse_open += 1
                    try:
                        last_id = await _read_events(r, tally, mine, last_id)
                    finally:
                        tally.sse_open -= 1
        except httpx.HTTPError as exc:
            tally.errors[f"sse {type(exc).__name__}"] += 1
            tally.note(exc)
        tally.sse_drops += 1
        await asyncio.sleep(SSE_RETRY_S)


async def _read_events(r: httpx.Response, tally: WatchTally, mine: set, last_id):
    event = None
    async for line in r.aiter_lines():
        if line.startswith("id:"):
            last_id = line[3:].strip()
        elif line.startswith("event:"):
            event = line[6:].strip()
        elif line.startswith("data:"):
            tally.sse_events += 1
            if event == "revision":
                survey_id = json.loads(line[5:]).get("survey_id")
                if survey_id is not None and survey_id not in mine:
                    mine.add(survey_id)
                    tally.arrivals.setdefault(survey_id, []).append(time.perf_counter())
        elif not line:
            event = None
    return last_id


async def _long_poll(client: httpx.AsyncClient, index: int, path: str, after: int, tally) -> None:
    """One long-poll client. A failed request counts, with how long its connection had been
    idle before it went out and how long it then waited: a kept-alive connection the server
    closes as the request goes out fails at once, after keep_alive_timeout_s of idling."""
    answered = time.perf_counter()
    while True:
        sent = time.perf_counter()
        try:
            r = await client.get(path, params={"after": after, "timeout": 30})
        except httpx.HTTPError as exc:
            tally.errors[f"long-poll {type(exc).__name__}"] += 1
            tally.note(exc)
            tally.poll_failures.append((sent - answered, time.perf_counter() - sent))
            tally.polls_ok.discard(index)
            await asyncio.sleep(1.0)
            continue
        answered = time.perf_counter()
        tally.statuses[r.status_code] += 1
        if r.status_code != 200:
            tally.polls_ok.discard(index)
            await asyncio.sleep(1.0)
            continue
        tally.polls_ok.add(index)
        revisions = r.json()
        tally.poll_answers += 1
        tally.poll_revisions += len(revisions)
        after = max([after, *(rev["number"] for rev in revisions)])


async def watch(config: dict) -> None:
    """Prints ``ready <s until every SSE stream was answered>`` once the long-polls wait too;
    on a line on stdin prints the tally as JSON (the connected counts taken before the
    watchers are stopped)."""
    n = config["sse"] + config["long_polls"]
    limits = httpx.Limits(max_connections=n + 10, max_keepalive_connections=n + 10)
    tally = WatchTally()
    async with httpx.AsyncClient(
        base_url=config["base"],
        headers={"Authorization": f"Bearer {config['token']}"},
        limits=limits,
        timeout=httpx.Timeout(60.0, read=None, pool=None),
    ) as client:
        t0 = time.perf_counter()
        tasks = [asyncio.create_task(_sse(client, tally)) for _ in range(config["sse"])]
        while tally.sse_open < config["sse"] and time.perf_counter() - t0 < 120:
            await asyncio.sleep(0.05)
        answered_s = time.perf_counter() - t0
        path = f"/v1/sites/{SITE}/designs/{config['design_id']}/revisions"
        tasks += [
            asyncio.create_task(_long_poll(client, i, path, config["after"], tally))
            for i in range(config["long_polls"])
        ]
        await asyncio.sleep(1.0)  # the long-polls are waiting by now
        print(f"ready {answered_s:.3f}", flush=True)
        await asyncio.get_running_loop().run_in_executor(None, sys.stdin.readline)
        out = {
            "sse_open": tally.sse_open,
            "polls_ok": len(tally.polls_ok),
            **{k: getattr(tally, k) for k in ("sse_drops", "sse_events", "arrivals")},
            **{k: getattr(tally, k) for k in ("poll_revisions", "poll_answers")},
            "poll_failures": tally.poll_failures,
            "statuses": dict(tally.statuses),
            "errors": dict(tally.errors),
            "error_samples": tally.error_samples,
        }
        for task in tasks:
            task.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
    print(json.dumps(out), flush=True)


class Watchers:
    """The watcher process (``bench/load.py --watch CONFIG``): started, then stopped for its tally."""

    def __init__(self, config: dict):
        self.proc = subprocess.Popen(
            [sys.executable, __file__, "--watch", json.dumps(config)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        line = self.proc.stdout.readline().split()
        if not line or line[0] != "ready":
            self.proc.kill()
            raise RuntimeError("the watcher process did not start")
        self.connect_s = float(line[1])

    def stop(self) -> dict:
        out, _ = self.proc.communicate("stop\n", timeout=120)
        got = json.loads(out.strip().splitlines()[-1])
        got["arrivals"] = {int(k): v for k, v in got["arrivals"].items()}
        return got


# --- one database ----------------------------------------------------------------------


def setup_site(c: httpx.Client, frame: dict, first: bytes) -> int:
    """The site, its first survey and the S-curve design; the design's id."""
    c.post("/v1/sites", json={"name": SITE, "frame": frame}).raise_for_status()
    c.post(f"/v1/sites/{SITE}/surveys", content=first, params={"format": "npy"}).raise_for_status()
    spec = json.loads(SPEC_PATH.read_text())
    r = c.post(f"/v1/sites/{SITE}/designs", json={"name": "load", "spec": spec})
    r.raise_for_status()
    return r.json()["id"]


def revisions_of(c: httpx.Client, design_id: int) -> list[dict]:
    out: list[dict] = []
    while True:
        after = out[-1]["number"] if out else 0
        page = c.get(
            f"/v1/sites/{SITE}/designs/{design_id}/revisions",
            params={"after": after, "limit": 1000},
        )
        page.raise_for_status()
        if not page.json():
            return out
        out += page.json()


def revision_lags(revisions: list[dict], acks: list[Ack]) -> list[float]:
    """Upload start -> its revision stored (the revision's created_at), s."""
    stored = {}
    for rev in revisions:
        if rev["survey_id"] is not None:
            stored.setdefault(rev["survey_id"], datetime.fromisoformat(rev["created_at"]))
    return [
        stored[a.survey_id].timestamp() - a.started_wall_s for a in acks if a.survey_id in stored
    ]


def event_lags(arrivals: dict[int, list[float]], acks: list[Ack]) -> list[float]:
    """Upload start -> its revision event on each SSE stream, s."""
    started = {a.survey_id: a.started_mono_s for a in acks}
    return [t - started[sid] for sid, ts in arrivals.items() if sid in started for t in ts]


@dataclass
class Check:
    """Nothing lost: acknowledged surveys missing from the API, with unfinished jobs, failed."""

    missing: list[int]
    unended: list[int]
    failed: int
    jobs: int
    statuses: Counter


def check_kept(c: httpx.Client, acks: list[Ack]) -> Check:
    statuses: Counter = Counter()
    listed = c.get(f"/v1/sites/{SITE}/surveys", params={"limit": 1000})
    statuses[listed.status_code] += 1
    ids = {s["id"] for s in listed.json()} if listed.status_code == 200 else set()
    missing, unended, failed, jobs = [], [], 0, 0
    for sid in sorted({a.survey_id for a in acks}):
        if sid not in ids:  # the list holds the newest 1000: ask for the older ones one by one
            r = c.get(f"/v1/sites/{SITE}/surveys/{sid}")
            statuses[r.status_code] += 1
            if r.status_code != 200:
                missing.append(sid)
                continue
        r = c.get(f"/v1/sites/{SITE}/surveys/{sid}/jobs")
        statuses[r.status_code] += 1
        states = [j["state"] for j in r.json()] if r.status_code == 200 else ["?"]
        jobs += len(states)
        failed += states.count("failed")
        if not states or any(s not in ("done", "failed") for s in states):
            unended.append(sid)
    return Check(missing, unended, failed, jobs, statuses)


def run_database(name: str, db_url: str, args, frame: dict, bodies: list[bytes]) -> dict:
    with tempfile.TemporaryDirectory(prefix="embank-load-") as tmp:
        token = admin_token(db_url)
        server = Server(db_url, Path(tmp), args.server_env)
        try:
            return _measure(name, server, token, args, frame, bodies)
        finally:
            server.stop()


def _measure(name: str, server: Server, token: str, args, frame: dict, bodies) -> dict:
    auth = {"Authorization": f"Bearer {token}"}
    with httpx.Client(base_url=server.url, headers=auth, timeout=120) as c:
        design_id = setup_site(c, frame, bodies[0])
        drain(server.url, args.drain_timeout_s)
        base = upload_for(server.url, token, bodies[1:], 1, args.baseline_s)
        drain(server.url, args.drain_timeout_s)
        after = max([0, *(r["number"] for r in revisions_of(c, design_id))])
        idle_mib = server.rss_mib()
        server.reset_peak()
        sampler = Sampler(server, args.sample_s)
        sampler.start()
        watchers = Watchers(
            {"base": server.url, "token": token, "design_id": design_id, "after": after}
            | {"sse": args.sse, "long_polls": args.long_polls}
        )
        load_t0 = time.perf_counter() - sampler.t0
        load = upload_for(server.url, token, bodies[1:], args.uploaders, args.duration_s)
        drain_s = drain(server.url, args.drain_timeout_s)
        watched = watchers.stop()
        sampler.stop()
        revisions = revisions_of(c, design_id)
        kept = check_kept(c, load.acks + base.acks)
    return {
        "name": name,
        "base": base,
        "load": load,
        "base_rev": revision_lags(revisions, base.acks),
        "load_rev": revision_lags(revisions, load.acks),
        "event": event_lags(watched["arrivals"], load.acks),
        "watched": watched,
        "connect_s": watchers.connect_s,
        "samples": [(t - load_t0, n, mib) for t, n, mib in sampler.samples],
        "sampler_failures": sampler.failures,
        "drain_s": drain_s,
        "rss": (idle_mib, server.peak_mib(), server.rss_mib()),
        "kept": kept,
        "log_errors": server.error_lines(),
        "load_avg": os.getloadavg()[0],
    }


# --- the report ------------------------------------------------------------------------


def over_time(samples, duration_s: float, steps: int = 6) -> str:
    """The backlog at steps even instants of the load (the last sample before each)."""
    out = []
    for k in range(steps + 1):
        t = duration_s * k / steps
        before = [n for s, n, _ in samples if s <= t + 0.5]
        out.append(str(before[-1]) if before else "-")
    return " ".join(out)


def watcher_errors(w: dict) -> str:
    if not w["poll_failures"]:
        return str(w["errors"] or "-")
    idle, waited = np.array(w["poll_failures"]).T
    return (
        f"{w['errors']} (the failed long-polls' connections idle {idle.min():.1f}-"
        f"{idle.max():.1f} s before, failing {waited.min():.1f}-{waited.max():.1f} s after)"
    )


def rows(r: dict, args) -> list[tuple[str, str]]:
    load, base, w = r["load"], r["base"], r["watched"]
    lat = [a.latency_s for a in load.acks]
    base_lat = [a.latency_s for a in base.acks]
    ra = load.retry_after_s + base.retry_after_s
    others = {k: v for k, v in load.statuses.items() if k not in (200, 201, 503)}
    idle, peak, end = r["rss"]
    pending = [n for _, n, _ in r["samples"]]
    replayed = sum(a.replayed for a in load.acks)
    return [
        (
            "uploads acknowledged (201 / replayed 200), per s",
            f"{len(load.acks) - replayed} / {replayed}, {len(load.acks) / args.duration_s:.1f}",
        ),
        (
            "uploads refused (503 with Retry-After / without)",
            f"{len(load.retry_after_s)} / {load.bare_503}",
        ),
        (
            "Retry-After s (min / median / max)",
            "-" if not ra else f"{min(ra):g} / {np.median(ra):g} / {max(ra):g}",
        ),
        ("other answers, transport errors", f"{dict(others) or '-'}, {dict(load.errors) or '-'}"),
        ("upload p50 / p95 s", f"{pct(lat, 50):.3f} / {pct(lat, 95):.3f}"),
        (
            "baseline: 1 uploader, no watchers: uploads, refused, p95 s",
            f"{len(base.acks)}, {len(base.retry_after_s)}, {pct(base_lat, 95):.3f}",
        ),
        ("upload p95 ratio to the baseline", f"{pct(lat, 95) / pct(base_lat, 95):.2f}x"),
        (
            "upload -> revision stored p50 / p95 s",
            f"{pct(r['load_rev'], 50):.2f} / {pct(r['load_rev'], 95):.2f}",
        ),
        (
            "  baseline p95 s, ratio",
            f"{pct(r['base_rev'], 95):.2f}, {pct(r['load_rev'], 95) / pct(r['base_rev'], 95):.1f}x",
        ),
        ("upload -> revision event p95 s (every stream)", f"{pct(r['event'], 95):.2f}"),
        (
            "job backlog max; every 1/6 of the run",
            f"{max(pending, default=0)}; {over_time(r['samples'], args.duration_s)}",
        ),
        ("drain after the run s", "not drained" if r["drain_s"] is None else f"{r['drain_s']:.1f}"),
        ("server RSS MiB idle / peak / end", f"{idle:.0f} / {peak:.0f} / {end:.0f}"),
        (
            "SSE connected at the end / drops; events delivered",
            f"{w['sse_open']} of {args.sse} / {w['sse_drops']}; {w['sse_events']}",
        ),
        (
            "long-polls answering at the end; revisions delivered",
            f"{w['polls_ok']} of {args.long_polls}; {w['poll_revisions']}",
        ),
        (
            "watchers: all SSE answered after s; their errors",
            f"{r['connect_s']:.2f}; {watcher_errors(w)}",
        ),
        ("load average at the end", f"{r['load_avg']:.1f}"),
    ]


def verdicts(r: dict, args) -> list[tuple[bool, str]]:
    pending = max((n for _, n, _ in r["samples"]), default=0)
    kept: Check = r["kept"]
    acks = len(r["load"].acks) + len(r["base"].acks)
    fives = Counter()
    for tally in (r["load"], r["base"]):
        fives.update({k: v for k, v in tally.statuses.items() if k >= 500 and k != 503})
        fives["503 without Retry-After"] += tally.bare_503
    for got in (r["watched"]["statuses"], kept.statuses):
        fives.update({str(k): v for k, v in got.items() if int(k) >= 500})
    fives = +fives
    refused = len(r["load"].retry_after_s) + len(r["base"].retry_after_s)
    return [
        (
            pending <= args.max_backlog and r["drain_s"] is not None,
            f"backlog bounded: at most {pending} unfinished jobs (limit {args.max_backlog}), "
            + (
                f"drained {r['drain_s']:.1f} s after the run"
                if r["drain_s"] is not None
                else f"NOT drained {args.drain_timeout_s:g} s after the run"
            ),
        ),
        (
            not kept.missing and not kept.unended,
            f"nothing lost: {acks - len(kept.missing)} of {acks} acknowledged surveys listed, "
            f"{acks - len(kept.unended)} with every job ended ({kept.jobs} jobs, "
            f"{kept.failed} failed)",
        ),
        (
            not fives,
            f"no 5xx: {dict(fives) or 'none'} (besides {refused} 503 with Retry-After to uploads)",
        ),
    ]


def report(results: list[dict], args) -> None:
    names = [r["name"] for r in results]
    table = [rows(r, args) for r in results]
    print(f"\n| figure | {' | '.join(names)} |\n|---|{'---|' * len(names)}")
    for i, (label, _) in enumerate(table[0]):
        print(f"| {label} | {' | '.join(t[i][1] for t in table)} |")
    print()
    for r in results:
        for ok, text in verdicts(r, args):
            print(f"{r['name']}: {'PASS' if ok else 'FAIL'} {text}")
        for sample in r["watched"]["error_samples"]:
            print(f"{r['name']}: a watcher's error: {sample}")
        for line in r["log_errors"][-5:]:
            print(f"{r['name']}: server log: {line[:300]}")


def databases(which: list[str]):
    """(name, SQLAlchemy URL, cleanup) of each database asked for and available."""
    from tests.support.postgres import fresh_database, postgres_available, sqlalchemy_url

    for name in which:
        if name == "sqlite":
            with tempfile.TemporaryDirectory(prefix="embank-load-db-") as tmp:
                yield name, f"sqlite:///{tmp}/load.db"
        elif not postgres_available():
            print("postgres: skipped (no server at 127.0.0.1:5432)")
        else:
            with fresh_database("embank_load") as dsn:
                yield name, sqlalchemy_url(dsn)


def site_backlog_limit(server_env: dict[str, str]) -> int:
    """The unfinished jobs past which the server refuses a site's uploads
    (Settings.site_max_pending_jobs as the server reads it; /readyz's limit before it was)."""
    from embank.service.http.routes.ops import BACKLOG_LIMIT
    from embank.service.settings import Settings

    env = {**os.environ, **server_env}
    field = Settings.model_fields.get("site_max_pending_jobs")
    if field is None:
        return BACKLOG_LIMIT
    return int(env.get("EMBANK_SITE_MAX_PENDING_JOBS", field.default))


def raise_fd_limit() -> int:
    """The soft RLIMIT_NOFILE raised to the hard one (every watcher is a socket); the children
    inherit it."""
    _, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    resource.setrlimit(resource.RLIMIT_NOFILE, (hard, hard))
    return hard


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration-s", type=float, default=60.0)
    parser.add_argument("--uploaders", type=int, default=8)
    parser.add_argument("--sse", type=int, default=200)
    parser.add_argument("--long-polls", type=int, default=100)
    parser.add_argument("--baseline-s", type=float, default=15.0, help="1 uploader, no watchers")
    parser.add_argument("--databases", default="sqlite,postgres", help="sqlite, postgres")
    parser.add_argument(
        "--max-backlog",
        type=int,
        help="unfinished jobs the backlog may reach (default: the server's per-site limit "
        "and one upload in flight per uploader)",
    )
    parser.add_argument("--drain-timeout-s", type=float, default=600.0)
    parser.add_argument("--sample-s", type=float, default=0.5, help="backlog and RSS period")
    parser.add_argument(
        "--server-env", action="append", default=[], help="KEY=VALUE for embank serve"
    )
    args = parser.parse_args()
    args.server_env = dict(kv.split("=", 1) for kv in args.server_env)
    if args.max_backlog is None:
        args.max_backlog = site_backlog_limit(args.server_env) + args.uploaders
    nofile = raise_fd_limit()
    frame, bodies = survey_bodies()
    print(
        f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}; "
        f"{frame['rows']} x {frame['cols']} cells per NPY survey; {args.uploaders} uploaders "
        f"for {args.duration_s:g} s, {args.sse} SSE + {args.long_polls} long-polls "
        f"(RLIMIT_NOFILE {nofile})",
        flush=True,
    )
    results = []
    for name, url in databases(args.databases.split(",")):
        results.append(run_database(name, url, args, frame, bodies))
        print(f"{name}: done (load average {os.getloadavg()[0]:.2f})", flush=True)
    if results:
        report(results, args)


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "--watch":
        asyncio.run(watch(json.loads(sys.argv[2])))
    else:
        main()
