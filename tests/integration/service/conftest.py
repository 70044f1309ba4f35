"""Fixtures: a real uvicorn server on a loopback socket, on SQLite and on PostgreSQL."""

from __future__ import annotations

import sys
import uuid
from pathlib import Path

import httpx
import pytest

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))  # svc_helpers and the stand-in engine, by name

from svc_helpers import PG_ADMIN_DSN, postgres_available, start_server  # noqa: E402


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


@pytest.fixture()
def own_pg_url():
    """A PostgreSQL database of one test alone: no other test's server claims its jobs."""
    if not postgres_available():
        pytest.skip("PostgreSQL on 127.0.0.1:5432 is not running (start it with .ci/run)")
    import psycopg

    name = f"embank_own_{uuid.uuid4().hex[:10]}"
    with psycopg.connect(PG_ADMIN_DSN, autocommit=True) as conn:
        conn.execute(f'CREATE DATABASE "{name}"')
    yield f"postgresql+psycopg://postgres@127.0.0.1:5432/{name}"
    with psycopg.connect(PG_ADMIN_DSN, autocommit=True) as conn:
        conn.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')


@pytest.fixture(params=["sqlite", "postgres"])
def own_db_url(request, tmp_path):
    """A database of one test alone, on SQLite and on PostgreSQL."""
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'own.db'}"
    return request.getfixturevalue("own_pg_url")


@pytest.fixture(scope="session")
def sqlite_url(tmp_path_factory):
    return f"sqlite:///{tmp_path_factory.mktemp('svc') / 'embank.db'}"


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
