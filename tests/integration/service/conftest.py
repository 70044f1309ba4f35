"""Fixtures: a real uvicorn server on a loopback socket, on SQLite and on PostgreSQL."""

from __future__ import annotations

import socket
import sys
import threading
import time
import uuid
from pathlib import Path

import httpx
import pytest

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))  # the stand-in engine, importable by name like in a subprocess

PG_ADMIN_DSN = "postgresql://postgres@127.0.0.1:5432/test"
ENGINE = "standin_engine:StandinEngine"


def postgres_available() -> bool:
    try:
        import psycopg

        with psycopg.connect(PG_ADMIN_DSN, connect_timeout=2):
            return True
    except Exception:
        return False


@pytest.fixture(scope="session")
def pg_url():
    """A fresh PostgreSQL database for this test session, dropped at the end."""
    if not postgres_available():
        pytest.skip("PostgreSQL on 127.0.0.1:5432 is not running (start it with .ci/run)")
    import psycopg

    name = f"embank_test_{uuid.uuid4().hex[:10]}"
    with psycopg.connect(PG_ADMIN_DSN, autocommit=True) as conn:
        conn.execute(f'CREATE DATABASE "{name}"')
    yield f"postgresql+psycopg://postgres@127.0.0.1:5432/{name}"
    with psycopg.connect(PG_ADMIN_DSN, autocommit=True) as conn:
        conn.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')


@pytest.fixture(scope="session")
def sqlite_url(tmp_path_factory):
    return f"sqlite:///{tmp_path_factory.mktemp('svc') / 'embank.db'}"


def free_socket() -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.bind(("127.0.0.1", 0))
    return sock


class RunningServer:
    """create_app(settings) served by uvicorn in a thread on a loopback socket."""

    def __init__(self, settings):
        import uvicorn

        from service.app import create_app

        self.app = create_app(settings)
        self.sock = free_socket()
        self.url = f"http://127.0.0.1:{self.sock.getsockname()[1]}"
        config = uvicorn.Config(self.app, log_level="warning", access_log=False, lifespan="on")
        self.server = uvicorn.Server(config)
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
    from service.auth import create_token
    from service.settings import Settings
    from service.storage.db import Database

    db = Database(url)
    db.migrate()
    _, admin = create_token(db, role="admin", sites=["*"], label="tests")
    db.dispose()
    options = {"design_engine": ENGINE, "poll_interval_s": 0.05, "token_cache_s": 0.0, **overrides}
    settings = Settings(database_url=url, **options)
    server = RunningServer(settings)
    server.admin_token = admin
    return server


@pytest.fixture(scope="session", params=["sqlite", "postgres"])
def server(request):
    url = request.getfixturevalue("sqlite_url" if request.param == "sqlite" else "pg_url")
    running = start_server(url)
    running.backend = request.param
    yield running
    running.stop()


@pytest.fixture()
def admin(server):
    with httpx.Client(
        base_url=server.url, headers={"Authorization": f"Bearer {server.admin_token}"}, timeout=30
    ) as c:
        yield c


@pytest.fixture()
def site_name():
    return f"site-{uuid.uuid4().hex[:8]}"
