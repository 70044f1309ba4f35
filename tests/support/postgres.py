"""This machine's PostgreSQL on 127.0.0.1:5432 (trust auth, admin database ``test``): a fresh
database per use, dropped afterwards, as tests/integration/service/conftest.py makes them."""

from __future__ import annotations

import contextlib
import uuid
from collections.abc import Iterator

PG_ADMIN_DSN = "postgresql://postgres@127.0.0.1:5432/test"
PG_SERVER = "postgres@127.0.0.1:5432"


def postgres_available() -> bool:
    try:
        import psycopg

        with psycopg.connect(PG_ADMIN_DSN, connect_timeout=2):
            return True
    except Exception:
        return False


@contextlib.contextmanager
def fresh_database(prefix: str = "embank_test", *, template: str | None = None) -> Iterator[str]:
    """A new database, empty or a copy of the database named template (which no session may
    be connected to): yields its psycopg DSN, drops it (closing its sessions) at the end."""
    import psycopg

    name = f"{prefix}_{uuid.uuid4().hex[:10]}"
    copy = "" if template is None else f' TEMPLATE "{template}"'
    with psycopg.connect(PG_ADMIN_DSN, autocommit=True) as conn:
        conn.execute(f'CREATE DATABASE "{name}"{copy}')
    try:
        yield f"postgresql://{PG_SERVER}/{name}"
    finally:
        with psycopg.connect(PG_ADMIN_DSN, autocommit=True) as conn:
            conn.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')


def sqlalchemy_url(dsn: str) -> str:
    """The SQLAlchemy URL (psycopg 3 driver) of a psycopg DSN of fresh_database."""
    return dsn.replace("postgresql://", "postgresql+psycopg://", 1)


def database_name(dsn: str) -> str:
    return dsn.rsplit("/", 1)[1]


def terminate_backends(admin, name: str) -> int:
    """End every session connected to database name but admin's own (pg_terminate_backend),
    as a server restart or a network cut would; the number ended."""
    found = admin.execute(
        "SELECT pg_terminate_backend(pid) FROM pg_stat_activity "
        "WHERE datname = %s AND pid <> pg_backend_pid()",
        (name,),
    ).fetchall()
    return len(found)
