"""Uploads decoded in worker processes (service.ingest.decodes, issue 16 item 2): a decode past
DECODE_TIMEOUT_S is killed and answered 422, a worker killed mid-decode gives a 503 and is
replaced, SIGTERM during a decode exits 0 within the grace period, and no decode leaves a
file behind, not even when the service is SIGKILLed.

The slow upload is a GeoTIFF of 8000 x 8000 = 64 M cells of ones in LZMA-compressed tiles,
3 KB (the servers here allow that many cells; every tile reads the same bytes): GDAL inflates
it in C for 1.4-2.3 s, with no deadline check a thread could make, so only a process can be
stopped during it. (A sparse file of the review's kind and size took 0.46 s once a worker's
heap was warm, on a day this VM ran fast: inside the 0.5 s limit plus the kill margin.)
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx
import numpy as np
import pytest
from hostile_files import las_bytes, tif_slow
from svc_helpers import child_pids, free_socket, make_site, process_alive, start_server, wait_served

from embank.service.errors import PayloadTooLarge
from embank.service.http.serving import GRACEFUL_SHUTDOWN_S
from embank.service.ingest.decodes import KILL_MARGIN_S
from tests.support.polling import wait_until

# one pytest-xdist worker runs the module (--dist loadgroup): its module fixtures are made once
pytestmark = pytest.mark.xdist_group("decode_workers")
SLOW_SIDE = 8000  # cells a side of the slow GeoTIFF: 64 M
SLOW_CELLS = SLOW_SIDE**2  # the servers' max_cells, so that the header check lets it through
SITE_FRAME = {
    "origin_x_m": 0.0,
    "origin_y_m": 0.0,
    "resolution_m": 0.5,
    "rows": 40,
    "cols": 40,
    "crs": None,
}
TIF = {"Content-Type": "image/tiff"}


@pytest.fixture(scope="module")
def slow_tif(tmp_path_factory) -> bytes:
    return tif_slow(tmp_path_factory.mktemp("tif"), SLOW_SIDE)


@pytest.fixture(scope="module")
def laz(tmp_path_factory) -> bytes:
    """A drone survey of the whole 20 x 20 m site, z = 0.02 x: 16,000 points, 10 a cell, so
    about 99 % of the cells reach the gridding's 4 points and the site's first survey is a
    reference that knows the site (terrain.plausibility.reference_coverage)."""
    rng = np.random.default_rng(0)
    side_m = SITE_FRAME["resolution_m"] * SITE_FRAME["cols"]
    xy = rng.uniform(0.0, side_m, size=(16_000, 2))
    points = np.column_stack([xy, 0.02 * xy[:, 0]])
    return las_bytes(tmp_path_factory.mktemp("laz"), points, suffix=".laz", point_format=6)


@pytest.fixture()
def quick_limit(tmp_path):
    """A server whose decodes may take 0.5 s (on SQLite: a decode touches no database)."""
    server = start_server(
        f"sqlite:///{tmp_path / 'quick.db'}",
        decode_workers=True,
        decode_timeout_s=0.5,
        workers=0,
        max_cells=SLOW_CELLS,
    )
    yield server
    server.stop()


def _client(server) -> httpx.Client:
    return server.client(server.admin_token)


def _ready(server) -> None:
    server.app.state.ctx.decoder.wait_ready(60)


def _pids(server) -> list[int]:
    return server.app.state.ctx.decoder.worker_pids()


def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _idle_workers(pids: list[int], timeout_s: float = 60.0) -> list[int]:
    """pids once none of them used CPU for 0.3 s (their start-up imports are done)."""
    deadline = time.monotonic() + timeout_s
    before = [_cpu_s(pid) for pid in pids]
    while time.monotonic() < deadline:
        time.sleep(0.3)
        now = [_cpu_s(pid) for pid in pids]
        if now == before:
            return pids
        before = now
    raise AssertionError("the decode workers did not settle")


def _busy_worker(pids: list[int], timeout_s: float = 20.0) -> int:
    """The worker that has started burning CPU (the decode is under way)."""
    start = {pid: _cpu_s(pid) for pid in pids}
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for pid in pids:
            if _cpu_s(pid) - start[pid] > 0.2:
                return pid
        time.sleep(0.02)
    raise AssertionError("no decode worker got busy")


def test_a_decode_past_the_limit_is_killed_and_answered_422_while_the_service_answers(
    quick_limit, slow_tif, laz, site_name
):
    with _client(quick_limit) as c:
        make_site(c, site_name, SITE_FRAME)
        _ready(quick_limit)  # a worker's start is not part of the decode's time
        before = _pids(quick_limit)
        assert len(before) == 2
        health: list[float] = []
        stop = threading.Event()

        def poll_health():
            while not stop.is_set():
                t0 = time.perf_counter()
                assert c.get("/healthz").status_code == 200
                health.append(time.perf_counter() - t0)
                time.sleep(0.05)

        poller = threading.Thread(target=poll_health, daemon=True)
        poller.start()
        t0 = time.monotonic()
        r = c.post(f"/v1/sites/{site_name}/surveys", content=slow_tif, headers=TIF)
        took_s = time.monotonic() - t0
        stop.set()
        poller.join()
        assert r.status_code == 422, r.text
        assert r.headers["content-type"] == "application/problem+json"
        assert r.json()["detail"] == (
            "decoding the tif upload took longer than the limit of 0.5 s (decode_timeout_s)"
        )
        assert took_s < 0.5 + KILL_MARGIN_S + 1.0, took_s  # the kill, not the end of GDAL's read
        after = _pids(quick_limit)
        assert len(after) == 2 and len(set(after) - set(before)) == 1  # one killed, replaced
        assert health and max(health) < 0.5, health
        ok = c.post(f"/v1/sites/{site_name}/surveys", content=laz, params={"format": "laz"})
        assert ok.status_code == 201, ok.text


def test_a_worker_killed_mid_decode_gives_503_and_is_replaced(slow_tif, laz, site_name, tmp_path):
    server = start_server(
        f"sqlite:///{tmp_path / 'kill.db'}",
        decode_workers=True,
        decode_timeout_s=60,
        workers=0,
        max_cells=SLOW_CELLS,
    )
    try:
        with _client(server) as c:
            make_site(c, site_name, SITE_FRAME)
            answer: dict = {}
            sender = threading.Thread(
                target=lambda: answer.update(
                    r=c.post(f"/v1/sites/{site_name}/surveys", content=slow_tif, headers=TIF)
                )
            )
            _ready(server)
            before = _idle_workers(_pids(server))
            sender.start()
            victim = _busy_worker(before)
            os.kill(victim, signal.SIGKILL)
            sender.join(timeout=30)
            r = answer["r"]
            assert r.status_code == 503, r.text
            assert r.headers["content-type"] == "application/problem+json"
            assert r.json()["detail"] == (
                "the process decoding the tif upload ended (SIGKILL); send the upload again"
            )
            after = _pids(server)
            assert victim not in after and len(after) == 2
            ok = c.post(f"/v1/sites/{site_name}/surveys", content=laz, params={"format": "laz"})
            assert ok.status_code == 201, ok.text
    finally:
        server.stop()
    assert _pids(server) == []


# --- embank serve as deployed --------------------------------------------------------


class Served:
    """`embank serve` in its own session and TMPDIR, with a fresh admin token."""

    def __init__(self, tmp: Path):
        from embank.service.auth import create_token
        from embank.service.storage.db import Database

        db_url = f"sqlite:///{tmp / 'serve.db'}"
        db = Database(db_url)
        db.migrate()
        _, self.token = create_token(db, role="admin", sites=["*"])
        db.dispose()
        self.tmpdir = tmp / "tmp"
        self.tmpdir.mkdir()
        sock = free_socket()
        port = sock.getsockname()[1]
        sock.close()
        env = {**os.environ, "TMPDIR": str(self.tmpdir), "EMBANK_LOG_LEVEL": "WARNING"}
        env["EMBANK_MAX_CELLS"] = str(SLOW_CELLS)
        env["EMBANK_EXPORT_CACHE_DIR"] = str(tmp / "exports")
        self.log = tmp / "serve.log"
        with open(self.log, "wb") as out:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "embank", "serve", "--db", db_url, "--port", str(port)],
                env=env,
                stdout=out,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )
        self.url = f"http://127.0.0.1:{port}"
        wait_served(self.proc, self.url, log_path=self.log)

    def client(self) -> httpx.Client:
        headers = {"Authorization": f"Bearer {self.token}"}
        return httpx.Client(base_url=self.url, headers=headers, timeout=60)

    def upload_in_thread(self, site: str, body: bytes) -> tuple[threading.Thread, dict]:
        answer: dict = {}

        def send():
            try:
                with self.client() as c:
                    answer["r"] = c.post(f"/v1/sites/{site}/surveys", content=body, headers=TIF)
            except httpx.HTTPError as exc:
                answer["r"] = exc

        thread = threading.Thread(target=send, daemon=True)
        thread.start()
        return thread, answer

    def kill(self) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(10)


@pytest.fixture()
def served(tmp_path):
    running = Served(tmp_path)
    yield running
    running.kill()


def test_sigterm_during_a_decode_answers_503_and_exits_0_within_the_grace(
    served, slow_tif, site_name
):
    """SIGTERM to the process group, as `embank.processes.stop` and systemd send it."""
    with served.client() as c:
        make_site(c, site_name, SITE_FRAME)
    workers = _idle_workers(child_pids(served.proc.pid))
    assert len(workers) == 2
    thread, answer = served.upload_in_thread(site_name, slow_tif)
    _busy_worker(workers)
    t0 = time.monotonic()
    os.killpg(served.proc.pid, signal.SIGTERM)
    code = served.proc.wait(timeout=GRACEFUL_SHUTDOWN_S + 5)
    took_s = time.monotonic() - t0
    thread.join(timeout=10)
    assert code == 0, served.log.read_text()[-2000:]
    assert took_s < GRACEFUL_SHUTDOWN_S, took_s
    r = answer["r"]
    assert isinstance(r, httpx.Response) and r.status_code == 503, r
    assert "send" in r.json()["detail"]
    assert not [pid for pid in workers if process_alive(pid)]
    assert list(served.tmpdir.iterdir()) == []


def test_sigkill_of_the_service_during_a_decode_leaves_no_worker_and_no_file(
    served, slow_tif, site_name
):
    with served.client() as c:
        make_site(c, site_name, SITE_FRAME)
    workers = _idle_workers(child_pids(served.proc.pid))
    thread, _ = served.upload_in_thread(site_name, slow_tif)
    _busy_worker(workers)
    served.proc.kill()  # the service alone: its workers are orphaned, not signalled
    served.proc.wait(10)
    thread.join(timeout=10)
    alive = lambda: [pid for pid in workers if process_alive(pid)]  # noqa: E731
    assert wait_until(lambda: not alive(), deadline_s=10), alive()  # a watchdog looks each 1 s
    assert list(served.tmpdir.iterdir()) == []


def test_a_decode_over_the_worker_memory_limit_is_413_and_the_worker_stays(slow_tif):
    """RLIMIT_AS of the worker: its size after a small decode plus 40 MB, less than the
    64 M-cell map needs (256 MB of float32 alone): a MemoryError in the worker, a 413."""
    from embank.service.ingest.decodes import ProcessDecoder
    from embank.terrain.frame import MapFrame
    from embank.terrain.io.limits import ReadLimits

    frame = MapFrame(0.0, 0.0, 0.5, 40, 40, None)
    options = {
        "limits": ReadLimits(max_cells=SLOW_CELLS),
        "timeout_s": 60,
        "stopping": lambda: False,
    }
    small = _small_tif()

    def decoder(memory_bytes: int) -> ProcessDecoder:
        pool = ProcessDecoder(processes=1, memory_bytes=memory_bytes, in_process_bytes=0)
        pool.decode(small, "tif", frame, **options)
        return pool

    probe = decoder(0)
    (pid,) = probe.worker_pids()
    size_kib = int(
        next(
            line.split()[1]
            for line in Path(f"/proc/{pid}/status").read_text().splitlines()
            if line.startswith("VmPeak:")
        )
    )
    probe.close()
    limit = size_kib * 1024 + 40_000_000
    pool = decoder(limit)
    try:
        (pid,) = pool.worker_pids()
        with pytest.raises(PayloadTooLarge) as refused:
            pool.decode(slow_tif, "tif", frame, **options)
        assert str(refused.value) == (
            "decoding the tif upload needs more memory than a decode worker may use "
            f"({limit / 2**20:,.0f} MiB, decode_memory_bytes)"
        )
        assert pool.decode(small, "tif", frame, **options).elevation.frame.rows == 40
        assert pool.worker_pids() == [pid]
    finally:
        pool.close()


def _small_tif() -> bytes:
    from embank.terrain.elevation_map import ElevationMap
    from embank.terrain.frame import MapFrame
    from embank.terrain.io.geotiff import geotiff_bytes

    frame = MapFrame(0.0, 0.0, 0.5, 40, 40, None)
    return geotiff_bytes(ElevationMap.from_function(frame, lambda x, y: 0.02 * x + 0 * y))
