"""Small builders shared by the service tests."""

from __future__ import annotations

import socket
import sys
import threading
import time
from pathlib import Path

import numpy as np

from embank.schemas.maps import MapPayload
from embank.terrain.elevation_map import ElevationMap
from embank.terrain.frame import MapFrame
from tests.support.postgres import PG_ADMIN_DSN, postgres_available  # noqa: F401 (shared)

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))  # the stand-in engine, importable by name like in a subprocess

ENGINE = "svc_standin_engine:StandinEngine"
NO_DATUM_CHECK_M = 1e9


def free_socket() -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.bind(("127.0.0.1", 0))
    return sock


class RunningServer:
    """create_app(settings) served by uvicorn in a thread on a loopback socket."""

    def __init__(self, settings):
        import uvicorn

        from embank.service.http.app import create_app
        from embank.service.http.serving import server_for

        self.app = create_app(settings)
        self.sock = free_socket()
        self.url = f"http://127.0.0.1:{self.sock.getsockname()[1]}"
        config = uvicorn.Config(self.app, log_level="warning", access_log=False, lifespan="on")
        self.server = server_for(self.app, config)  # stop() ends open SSE streams, as serve does
        self.thread = threading.Thread(
            target=self.server.run, kwargs={"sockets": [self.sock]}, daemon=True
        )
        self.thread.start()
        deadline = time.monotonic() + 15
        while not self.server.started:
            if time.monotonic() > deadline or not self.thread.is_alive():
                raise RuntimeError("uvicorn did not start")
            time.sleep(0.02)

    def stop(self) -> None:
        self.server.should_exit = True
        self.thread.join(timeout=15)
        self.sock.close()


def start_server(url: str, **overrides):
    from embank.service.auth import create_token
    from embank.service.settings import Settings
    from embank.service.storage.db import Database

    db = Database(url)
    db.migrate()
    _, admin = create_token(db, role="admin", sites=["*"], label="tests")
    db.dispose()
    # The stand-in tests send whole-metre offsets of one ramp as distinct surveys: the
    # datum check (tests/integration/service/test_site_state.py) is off unless asked for.
    options = {
        "design_engine": ENGINE,
        "poll_interval_s": 0.05,
        "token_cache_s": 0.0,
        "max_datum_offset_m": NO_DATUM_CHECK_M,
        **overrides,
    }
    settings = Settings(database_url=url, **options)
    server = RunningServer(settings)
    server.admin_token = admin
    return server


FRAME = {
    "origin_x_m": 0.0,
    "origin_y_m": 0.0,
    "resolution_m": 1.0,
    "rows": 4,
    "cols": 5,
    "crs": None,
}
PAD = {"min_x_m": 0.0, "min_y_m": 0.0, "max_x_m": 5.0, "max_y_m": 4.0}


def ramp_map(frame: dict = FRAME, *, offset_m: float = 0.0) -> ElevationMap:
    """z = x + offset on the frame (x of cell centres)."""
    f = MapFrame(**frame)
    return ElevationMap.from_function(f, lambda x, y: x + offset_m + 0 * y)


def map_json(elevation: ElevationMap) -> str:
    return MapPayload.from_domain(elevation).model_dump_json()


def make_site(client, name: str, frame: dict = FRAME) -> dict:
    r = client.post("/v1/sites", json={"name": name, "frame": frame})
    assert r.status_code == 201, r.text
    return r.json()


def upload(client, site: str, elevation: ElevationMap, **params):
    return client.post(
        f"/v1/sites/{site}/surveys",
        content=map_json(elevation),
        headers={"Content-Type": "application/json"},
        params=params,
    )


def wait_revision(client, site: str, design_id: int, number: int, timeout_s: float = 20.0) -> dict:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        r = client.get(
            f"/v1/sites/{site}/designs/{design_id}/revisions",
            params={"after": number - 1, "timeout": 5},
        )
        assert r.status_code == 200, r.text
        for rev in r.json():
            if rev["number"] == number:
                return rev
    raise AssertionError(f"revision {number} of design {design_id} did not appear")


def npy_bytes(z: np.ndarray) -> bytes:
    import io

    out = io.BytesIO()
    np.save(out, z)
    return out.getvalue()


def wait_served(proc, url: str, *, timeout_s: float = 60.0, log_path: Path | None = None) -> None:
    """Return once `url`/healthz answers 200; else kill the `embank serve` process and raise
    (with its log when log_path is given)."""
    import httpx

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            if httpx.get(url + "/healthz", timeout=1).status_code == 200:
                return
        except httpx.TransportError:
            time.sleep(0.1)
    proc.kill()
    log = "" if log_path is None else ": " + log_path.read_text()
    raise RuntimeError("embank serve did not come up" + log)


def process_alive(pid: int) -> bool:
    """Whether process pid exists and is not a zombie (from /proc)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(") ", 1)[1][0] != "Z"
    except FileNotFoundError:
        return False


def child_pids(pid: int) -> list[int]:
    """The processes whose parent is pid (a service's decode workers, compute processes), from /proc."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            parent = int(stat.read_text().rsplit(")", 1)[1].split()[1])
        except OSError:  # ended meanwhile
            continue
        if parent == pid:
            found.append(int(stat.parent.name))
    return found
