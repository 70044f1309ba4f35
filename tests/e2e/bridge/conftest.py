"""Fixtures for the whole loop: the real service (uvicorn on a loopback socket, SQLite) and a
small site whose design the simulated excavator can build in a few seconds."""

from __future__ import annotations

import copy
import io
import json
import socket
import threading
from pathlib import Path

import httpx
import numpy as np
import pytest

from tests.support.polling import wait_until

EXAMPLE = Path(__file__).resolve().parents[3] / "examples" / "s-curve.json"
FRAME = {"origin_x_m": 0.0, "origin_y_m": 0.0, "resolution_m": 0.1, "rows": 130, "cols": 140}


class Service:
    """create_app(settings) served by uvicorn in a thread; admin token in .token."""

    def __init__(self, db_url: str, **settings):
        import uvicorn

        from embank.service.auth import create_token
        from embank.service.http.app import create_app
        from embank.service.settings import Settings
        from embank.service.storage.db import Database

        db = Database(db_url)
        db.migrate()
        _, self.token = create_token(db, role="admin", sites=["*"], label="bridge e2e")
        db.dispose()
        self.app = create_app(
            Settings(database_url=db_url, poll_interval_s=0.05, token_cache_s=0.0, **settings)
        )
        self.sock = socket.socket()
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.bind(("127.0.0.1", 0))
        self.url = f"http://127.0.0.1:{self.sock.getsockname()[1]}"
        config = uvicorn.Config(self.app, log_level="warning", access_log=False, lifespan="on")
        self.server = uvicorn.Server(config)
        self.thread = threading.Thread(
            target=self.server.run, kwargs={"sockets": [self.sock]}, daemon=True
        )
        self.thread.start()
        if not wait_until(lambda: self.server.started, deadline_s=20):
            raise RuntimeError("uvicorn did not start")

    def client(self) -> httpx.Client:
        return httpx.Client(
            base_url=self.url, headers={"Authorization": f"Bearer {self.token}"}, timeout=60
        )

    def stop(self) -> None:
        self.server.should_exit = True
        self.thread.join(timeout=20)
        self.sock.close()


def small_spec() -> dict:
    """The example S-curve spec on a straight 3 m line in the middle of the small site."""
    spec = copy.deepcopy(json.loads(EXAMPLE.read_text()))
    spec["name"] = "small"
    spec["design_line"]["points"] = [[5.0 + 0.5 * k, 7.0] for k in range(7)]
    spec["extent"]["max_offset_m"] = 4.0
    return spec


def ground_npy() -> tuple[np.ndarray, bytes]:
    rows, cols = FRAME["rows"], FRAME["cols"]
    x = (np.arange(cols) + 0.5) * FRAME["resolution_m"]
    z = np.tile(400.0 + 0.01 * x, (rows, 1)).astype(np.float32)
    buf = io.BytesIO()
    np.save(buf, z)
    return z, buf.getvalue()


def make_site(c: httpx.Client, name: str) -> int:
    """Create the site, its first survey and the design; returns the design id."""
    assert c.post("/v1/sites", json={"name": name, "frame": FRAME}).status_code == 201
    _, body = ground_npy()
    r = c.post(
        f"/v1/sites/{name}/surveys",
        params={"source": "drone", "format": "npy"},
        content=body,
        headers={"Content-Type": "application/x-npy"},
    )
    assert r.status_code == 201, r.text
    r = c.post(f"/v1/sites/{name}/designs", json={"name": "small", "spec": small_spec()})
    assert r.status_code == 201, r.text
    return r.json()["id"]


@pytest.fixture
def db_url(tmp_path):
    return f"sqlite:///{tmp_path / 'embank.db'}"
