"""Back-pressure and outages answered as such: a site with too many jobs waiting refuses
uploads with 503 + Retry-After (storing nothing) while other sites still take theirs; a
database out of reach (PostgreSQL backends terminated and new connections refused, SQLite
locked) is a 503 problem+json with Retry-After, not a 500 "OperationalError"; /readyz says
the database is down without its error text; --insecure-dev refuses a non-loopback host."""

from __future__ import annotations

import contextlib
import sqlite3

import psycopg
import pytest
from sqlalchemy.exc import OperationalError
from svc_helpers import PAD, make_site, ramp_map, start_server, upload

from embank.cli import main
from tests.support.polling import wait_until
from tests.support.postgres import (
    PG_ADMIN_DSN,
    database_name,
    fresh_database,
    sqlalchemy_url,
    terminate_backends,
)

MAX_PENDING = 2


@pytest.fixture(scope="module", params=["sqlite", "postgres"])
def idle_server(request, tmp_path_factory):
    """No job workers: every job stays pending, so a site's backlog only grows (on a database
    of its own: no other server's workers take its jobs)."""
    with contextlib.ExitStack() as stack:
        if request.param == "sqlite":
            url = f"sqlite:///{tmp_path_factory.mktemp('backlog') / 'backlog.db'}"
        else:
            template = request.getfixturevalue("pg_template")
            dsn = stack.enter_context(fresh_database("embank_backlog", template=template))
            url = sqlalchemy_url(dsn)
        server = start_server(url, workers=0, site_max_pending_jobs=MAX_PENDING)
        yield server
        server.stop()


def test_uploads_past_a_sites_pending_jobs_get_503_with_retry_after_and_store_nothing(
    idle_server, site_name
):
    other = f"{site_name}-other"
    with idle_server.client(idle_server.admin_token) as c:
        make_site(c, site_name)
        make_site(c, other)
        assert upload(c, site_name, ramp_map()).status_code == 201  # no design: no job
        r = c.post(f"/v1/sites/{site_name}/designs", json={"name": "d", "spec": {"pad": PAD}})
        assert r.status_code == 201, r.text  # its revision 1 is made in the request
        accepted = [upload(c, site_name, ramp_map(offset_m=k)).status_code for k in (1, 2, 3)]
        surveys_before = c.get(f"/v1/sites/{site_name}/surveys").json()
        refused = upload(c, site_name, ramp_map(offset_m=4))
        surveys_after = c.get(f"/v1/sites/{site_name}/surveys").json()
        elsewhere = upload(c, other, ramp_map())
    assert accepted == [201] * 3  # with 0, 1 and 2 jobs pending: not more than the limit
    assert refused.status_code == 503, refused.text
    assert refused.headers["retry-after"] == "5"
    assert refused.headers["content-type"] == "application/problem+json"
    assert refused.json()["type"].endswith("/site-backlogged")
    assert refused.json()["detail"] == (
        f"site {site_name!r} has 3 jobs waiting, more than the limit of {MAX_PENDING} "
        "(site_max_pending_jobs); send the survey again in 5 s"
    )
    assert surveys_after == surveys_before and len(surveys_after) == 4
    assert elsewhere.status_code == 201  # the limit is the site's own


@pytest.mark.parametrize("idle_server", ["sqlite"], indirect=True)
def test_a_locked_sqlite_database_is_a_503_with_retry_after(idle_server):
    def locked():
        raise OperationalError(
            "INSERT INTO surveys ...", {}, sqlite3.OperationalError("database is locked")
        )

    idle_server.app.add_api_route("/test-only/locked", locked)
    with idle_server.client(idle_server.admin_token) as c:
        r = c.get("/test-only/locked")
    assert r.status_code == 503 and r.headers["retry-after"] == "2"
    assert r.headers["content-type"] == "application/problem+json"
    assert r.json()["detail"] == "the database did not answer (OperationalError); retry in 2 s"


@pytest.fixture()
def pg_server(own_pg_url):
    server = start_server(own_pg_url)
    server.db_name = database_name(own_pg_url)
    yield server
    server.stop()


def test_a_dropped_postgresql_database_is_a_503_and_readyz_names_no_error_text(pg_server):
    with (
        pg_server.client(pg_server.admin_token) as c,
        psycopg.connect(PG_ADMIN_DSN, autocommit=True) as admin,
    ):
        assert c.get("/v1/sites").status_code == 200
        assert terminate_backends(admin, pg_server.db_name) >= 1
        reconnected = c.get("/v1/sites")  # the pool sees the dead connections, opens new ones
        admin.execute(f'ALTER DATABASE "{pg_server.db_name}" ALLOW_CONNECTIONS false')
        try:
            terminate_backends(admin, pg_server.db_name)
            dropped = c.get("/v1/sites")
            ready = c.get("/readyz")
        finally:
            admin.execute(f'ALTER DATABASE "{pg_server.db_name}" ALLOW_CONNECTIONS true')
        assert wait_until(lambda: c.get("/v1/sites").status_code == 200, deadline_s=15)
    assert reconnected.status_code == 200
    assert dropped.status_code == 503, dropped.text
    assert dropped.headers["retry-after"] == "2"
    assert dropped.headers["content-type"] == "application/problem+json"
    assert dropped.json()["type"].endswith("/database-unavailable")
    assert ready.status_code == 503
    assert ready.json()["checks"]["database"] == {
        "ok": False,
        "error": "the database did not answer (its error is in the service log)",
    }
    assert pg_server.db_name not in ready.text and "connection" not in ready.text


@pytest.mark.parametrize(
    ("argv", "env"),
    [
        (["--insecure-dev", "--host", "0.0.0.0"], {}),
        (["--host", "::"], {"EMBANK_INSECURE_DEV": "1"}),
        (["--insecure-dev", "--host", "192.0.2.1"], {}),
    ],
    ids=["flag-any-address", "env-any-address", "flag-other-host"],
)
def test_insecure_dev_refuses_a_non_loopback_host(argv, env, monkeypatch, capsys):
    for name, value in env.items():
        monkeypatch.setenv(name, value)
    # a database URL that cannot open: refused before it is opened (else a quick other 2)
    code = main(["serve", "--db", "nosuchdialect://nowhere", *argv])
    host = argv[argv.index("--host") + 1]
    assert code == 2
    assert capsys.readouterr().err == (
        "embank serve: --insecure-dev lets every request act as admin without a token, so it "
        f"binds a loopback address only (127.0.0.1, ::1, localhost), not --host {host}\n"
    )
