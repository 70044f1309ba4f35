"""Small builders shared by the service tests."""

from __future__ import annotations

import shutil
import socket
import sys
import tempfile
import threading
import time
import warnings
from pathlib import Path

import httpx
import numpy as np

from embank.schemas.maps import MapPayload
from embank.terrain.elevation_map import ElevationMap
from embank.terrain.frame import MapFrame
from tests.support.polling import wait_until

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


class _Socket:
    """uvicorn serving an app whose lifespan runs elsewhere, in a thread on a loopback socket."""

    def __init__(self, app):
        import uvicorn

        from embank.service.http.serving import server_for

        self.sock = free_socket()
        self.url = f"http://127.0.0.1:{self.sock.getsockname()[1]}"
        config = uvicorn.Config(app, log_level="warning", access_log=False, lifespan="off")
        self.server = server_for(app, config)  # stop() ends open SSE streams, as serve does
        self.thread = threading.Thread(
            target=self.server.run, kwargs={"sockets": [self.sock]}, daemon=True
        )
        self.thread.start()
        up = lambda: self.server.started or not self.thread.is_alive()  # noqa: E731
        wait_until(up, deadline_s=15, poll_s=0.01)
        if not self.server.started:
            raise RuntimeError("uvicorn did not start")

    def stop(self) -> None:
        self.server.should_exit = True
        self.thread.join(timeout=15)
        self.sock.close()


class _SharedTransport(httpx.BaseTransport):
    """The in-process transport of one app, shared by its clients: closing one client does
    not end the others' open requests (the server's stop() ends them)."""

    def __init__(self, transport: httpx.BaseTransport):
        self._transport = transport

    def handle_request(self, request: httpx.Request) -> httpx.Response:
        return self._transport.handle_request(request)


class InProcessServer:
    """An app of create_app(settings) in this process, with no socket: starlette's TestClient
    runs its lifespan (job workers, event hub, decode workers) and carries each request into
    the app's ASGI interface, streamed responses included, on one event loop thread.

    ``url`` serves the same app on a loopback socket as well, started at the first use, for a
    client that needs a socket (a generated client, a raw request head, a disconnect)."""

    BASE_URL = "http://testserver"

    def __init__(self, settings):
        from embank.service.http.app import create_app

        with warnings.catch_warnings():  # it would rather have httpx2, which it would then use
            warnings.filterwarnings("ignore", "Using `httpx` with `starlette.testclient`")
            from starlette.testclient import TestClient

        self.app = create_app(settings)
        self._test_client = TestClient(self.app, raise_server_exceptions=False)
        self._test_client.__enter__()
        self._transport = _SharedTransport(self._test_client._transport)
        self._socket: _Socket | None = None
        self._socket_lock = threading.Lock()
        self.scratch: list[str] = []  # folders removed once the server has stopped

    def client(self, token: str | None = None) -> httpx.Client:
        """A client of this app, with token as its bearer token (requests in process have no
        timeout: pytest-timeout ends a test that hangs)."""
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        return httpx.Client(base_url=self.BASE_URL, headers=headers, transport=self._transport)

    @property
    def url(self) -> str:
        with self._socket_lock:
            if self._socket is None:
                self._socket = _Socket(self.app)
            return self._socket.url

    def stop(self) -> None:
        if self._socket is not None:
            self._socket.stop()
        self._test_client.__exit__(None, None, None)
        for folder in self.scratch:
            shutil.rmtree(folder, ignore_errors=True)


def start_server(url: str, *, decode_workers: bool = False, **overrides) -> InProcessServer:
    """The app on database url in process, with an admin token (``admin_token``), the
    stand-in engine and a quick event poll.

    Uploads decode in the request thread, as small NPY and map JSON uploads do anyway; with
    decode_workers, the others (GeoTIFF, LAS/LAZ, PLY, points, large ones) decode in the
    service's worker processes, as Settings has it. Exports are cached in a folder of this
    server's own: a service removes the partial files of its folder as it starts."""
    from embank.service.auth import create_token
    from embank.service.settings import Settings
    from embank.service.storage.db import Database

    db = Database(url)
    db.migrate()
    _, admin = create_token(db, role="admin", sites=["*"], label="tests")
    db.dispose()
    exports = None if "export_cache_dir" in overrides else tempfile.mkdtemp(prefix="exports-")
    # The stand-in tests send whole-metre offsets of one ramp as distinct surveys: the
    # datum check (tests/integration/service/test_site_state.py) is off unless asked for.
    options = {
        "export_cache_dir": exports,
        "design_engine": ENGINE,
        "poll_interval_s": 0.05,
        "token_cache_s": 0.0,
        "max_datum_offset_m": NO_DATUM_CHECK_M,
        **({} if decode_workers else {"decode_processes": 0}),
        **overrides,
    }
    server = InProcessServer(Settings(database_url=url, **options))
    server.scratch += [exports] if exports else []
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

    def healthy() -> bool:
        try:
            return httpx.get(url + "/healthz", timeout=1).status_code == 200
        except httpx.TransportError:
            return False

    up = wait_until(lambda: proc.poll() is not None or healthy(), deadline_s=timeout_s)
    if up and proc.poll() is None:
        return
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
    """The processes whose parent is pid (a service's decode workers, compute processes),
    from /proc."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            parent = int(stat.read_text().rsplit(")", 1)[1].split()[1])
        except OSError:  # ended meanwhile
            continue
        if parent == pid:
            found.append(int(stat.parent.name))
    return found
