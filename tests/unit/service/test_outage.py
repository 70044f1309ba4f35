"""Which database errors are an outage (503 with Retry-After) and which a bug (500):
service.storage.outage.database_unavailable on the errors the two drivers raise."""

from __future__ import annotations

import sqlite3

import psycopg
import pytest
from sqlalchemy import exc as sa

from embank.service.storage.outage import database_unavailable


def _wrapped(kind: type[sa.DBAPIError], orig: Exception, *, invalidated: bool = False):
    return kind("SELECT 1", {}, orig, connection_invalidated=invalidated)


@pytest.mark.parametrize(
    "error",
    [
        _wrapped(sa.OperationalError, sqlite3.OperationalError("database is locked")),
        _wrapped(sa.OperationalError, sqlite3.OperationalError("database table is locked")),
        _wrapped(sa.OperationalError, sqlite3.OperationalError("unable to open database file")),
        _wrapped(sa.OperationalError, sqlite3.OperationalError("disk I/O error")),
        _wrapped(
            sa.OperationalError,
            psycopg.OperationalError("terminating connection due to administrator command"),
        ),
        _wrapped(sa.InterfaceError, psycopg.InterfaceError("the connection is closed")),
        _wrapped(sa.DatabaseError, psycopg.DatabaseError("server closed"), invalidated=True),
        sa.TimeoutError("QueuePool limit of size 10 overflow 20 reached"),
    ],
    ids=[
        "sqlite-locked",
        "sqlite-table-locked",
        "sqlite-cannot-open",
        "sqlite-io",
        "pg-terminated",
        "pg-closed",
        "invalidated",
        "pool-timeout",
    ],
)
def test_a_database_out_of_reach_is_an_outage(error):
    assert database_unavailable(error)


@pytest.mark.parametrize(
    "error",
    [
        _wrapped(sa.OperationalError, sqlite3.OperationalError("no such table: surveys")),
        _wrapped(sa.IntegrityError, sqlite3.IntegrityError("UNIQUE constraint failed")),
        _wrapped(sa.ProgrammingError, psycopg.ProgrammingError("syntax error")),
        ValueError("not a database error"),
        RuntimeError("database is locked"),  # the words alone, from elsewhere
    ],
    ids=["sqlite-no-table", "integrity", "pg-syntax", "value-error", "not-dbapi"],
)
def test_a_bug_is_not_an_outage(error):
    assert not database_unavailable(error)
