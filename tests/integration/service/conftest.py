"""Fixtures: the app in this process (svc_helpers.InProcessServer), on SQLite, and on
PostgreSQL too for the modules marked ``both_databases`` (the whole-API pass); databases of
one test alone."""

from __future__ import annotations

import sys
import uuid
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))  # svc_helpers and the stand-in engine, by name

from svc_helpers import start_server  # noqa: E402

from tests.support.postgres import (  # noqa: E402
    database_name,
    fresh_database,
    postgres_available,
    sqlalchemy_url,
)


def _need_postgres() -> None:
    if not postgres_available():
        pytest.skip("PostgreSQL on 127.0.0.1:5432 is not running (start it with .ci/run)")


@pytest.fixture(scope="session")
def pg_url():
    """A fresh PostgreSQL database for this test session, dropped at the end."""
    _need_postgres()
    with fresh_database("embank_test") as dsn:
        yield sqlalchemy_url(dsn)


@pytest.fixture(scope="session")
def pg_template():
    """The name of a migrated PostgreSQL database of this session, for own_pg_url to copy."""
    from embank.service.storage.db import Database

    _need_postgres()
    with fresh_database("embank_template") as dsn:
        db = Database(sqlalchemy_url(dsn))
        db.migrate()
        db.dispose()  # a template has no open session
        yield database_name(dsn)


@pytest.fixture()
def own_pg_url(pg_template):
    """A PostgreSQL database of one test alone (no other test's server claims its jobs),
    migrated: a copy of pg_template."""
    with fresh_database("embank_own", template=pg_template) as dsn:
        yield sqlalchemy_url(dsn)


@pytest.fixture(params=["sqlite", "postgres"])
def own_db_url(request, tmp_path):
    """A database of one test alone, on SQLite and on PostgreSQL."""
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'own.db'}"
    return request.getfixturevalue("own_pg_url")


@pytest.fixture(scope="session")
def sqlite_url(tmp_path_factory):
    return f"sqlite:///{tmp_path_factory.mktemp('svc') / 'embank.db'}"


def pytest_configure(config):
    config.addinivalue_line(
        "markers",
        "both_databases: the tests' `server` runs on SQLite and on PostgreSQL (else SQLite alone)",
    )


def pytest_generate_tests(metafunc):
    if "db_backend" in metafunc.fixturenames:
        both = metafunc.definition.get_closest_marker("both_databases") is not None
        backends = ["sqlite", "postgres"] if both else ["sqlite"]
        metafunc.parametrize("db_backend", backends, scope="session")


@pytest.fixture(scope="session")
def server(request, db_backend):
    """The app with the stand-in engine, in process, shared by the session's tests."""
    url = request.getfixturevalue("sqlite_url" if db_backend == "sqlite" else "pg_url")
    running = start_server(url, decode_workers=True)  # test_property sends every format
    running.backend = db_backend
    yield running
    running.stop()


@pytest.fixture()
def admin(server):
    with server.client(server.admin_token) as c:
        yield c


@pytest.fixture()
def site_name():
    return f"site-{uuid.uuid4().hex[:8]}"
