"""Engines and sessions: SQLite (WAL, one writer under BEGIN IMMEDIATE) or PostgreSQL.

``Database.write()`` opens a transaction that may write: on SQLite it begins with
``BEGIN IMMEDIATE`` so the single writer lock is taken up front (no upgrade deadlocks);
``Database.read()`` opens a plain read transaction (WAL readers never block).
"""

from __future__ import annotations

import contextlib
import itertools
import sqlite3
from collections.abc import Callable, Iterator
from importlib import resources
from pathlib import Path

from sqlalchemy import Connection, Engine, create_engine, event, make_url, text
from sqlalchemy.orm import Session, sessionmaker
from sqlalchemy.pool import ConnectionPoolEntry

from embank.service.storage.map_cache import MapCache

SQLITE_BUSY_TIMEOUT_MS = 30_000
MIGRATION_LOCK_ID = 0x656D62616E6B  # "embank": serialises migrations of several processes


class Database:
    """The engines of one database URL and sessions on them."""

    def __init__(self, url: str, *, pool_size: int = 10):
        url = normalized_url(url)
        self.url = url
        self.is_sqlite = url.startswith("sqlite")
        self.is_postgres = url.startswith("postgresql")
        if self.is_sqlite:
            self.write_engine = _sqlite_engine(url, immediate=True)
            self.read_engine = _sqlite_engine(url, immediate=False)
        else:
            self.write_engine = create_engine(
                url, pool_size=pool_size, max_overflow=20, pool_pre_ping=True
            )
            self.read_engine = self.write_engine
        self.survey_maps: MapCache = MapCache()  # survey id -> its ElevationMap
        self.states: MapCache = MapCache()  # survey id -> the site's FusedState after it
        self.state_heights: MapCache = MapCache()  # survey id -> its fused heights alone
        self._write = sessionmaker(self.write_engine, expire_on_commit=False)
        self._read = sessionmaker(self.read_engine, expire_on_commit=False)

    def state_caches(self) -> tuple[MapCache, MapCache]:
        """(states, state_heights): the caches store.state_map reads through."""
        return self.states, self.state_heights

    @contextlib.contextmanager
    def write(self) -> Iterator[Session]:
        """A session in one write transaction: committed on exit, rolled back on error."""
        with self._write() as session, session.begin():
            yield session

    @contextlib.contextmanager
    def read(self) -> Iterator[Session]:
        with self._read() as session, session.begin():
            yield session

    def ping(self) -> None:
        with self.read_engine.connect() as conn:
            conn.execute(text("SELECT 1"))

    def migrate(self) -> None:
        """Bring the schema to the newest Alembic revision (safe with several processes)."""
        from alembic import command
        from alembic.config import Config

        here = Path(str(resources.files("embank.service.storage")))  # alembic.ini, migrations/
        config = Config(str(here / "alembic.ini"))
        config.set_main_option("script_location", str(here / "migrations"))
        with self.write_engine.connect() as conn:
            if self.is_postgres:
                conn.execute(text("SELECT pg_advisory_lock(:k)"), {"k": MIGRATION_LOCK_ID})
                conn.commit()
            try:
                config.attributes["connection"] = conn
                command.upgrade(config, "head")
                conn.commit()
            finally:
                if self.is_postgres:
                    conn.execute(text("SELECT pg_advisory_unlock(:k)"), {"k": MIGRATION_LOCK_ID})
                    conn.commit()

    def commit_counter(self) -> Callable[[], int]:
        """A function whose value changes whenever a commit to the database may have happened.

        SQLite: ``PRAGMA data_version`` on a connection of the counter's own, opened at its
        first call (in the thread that polls): it changes when any other connection commits
        (https://sqlite.org/pragma.html#pragma_data_version), a few microseconds a call. An
        in-memory database, and PostgreSQL (which notifies instead), count every call.
        """
        database = make_url(self.url).database if self.is_sqlite else None
        if not database or database == ":memory:":
            calls = itertools.count()
            return lambda: next(calls)
        conn: list[sqlite3.Connection] = []

        def data_version() -> int:
            if not conn:
                conn.append(sqlite3.connect(database, timeout=SQLITE_BUSY_TIMEOUT_MS / 1000))
            return int(conn[0].execute("PRAGMA data_version").fetchone()[0])

        return data_version

    def dispose(self) -> None:
        self.write_engine.dispose()
        if self.read_engine is not self.write_engine:
            self.read_engine.dispose()


def normalized_url(url: str) -> str:
    """A PostgreSQL URL without a driver gets psycopg (3), the driver this project installs."""
    for prefix in ("postgresql://", "postgres://"):
        if url.startswith(prefix):
            return "postgresql+psycopg://" + url[len(prefix) :]
    return url


def _sqlite_engine(url: str, *, immediate: bool) -> Engine:
    engine = create_engine(
        url, connect_args={"check_same_thread": False, "timeout": SQLITE_BUSY_TIMEOUT_MS / 1000}
    )

    @event.listens_for(engine, "connect")
    def _on_connect(dbapi_connection: sqlite3.Connection, _record: ConnectionPoolEntry) -> None:
        # Let SQLAlchemy's "begin" event issue BEGIN itself (pysqlite's own is deferred).
        dbapi_connection.isolation_level = None
        cursor = dbapi_connection.cursor()
        cursor.execute("PRAGMA journal_mode=WAL")
        cursor.execute("PRAGMA synchronous=FULL")
        cursor.execute(f"PRAGMA busy_timeout={SQLITE_BUSY_TIMEOUT_MS}")
        cursor.execute("PRAGMA foreign_keys=ON")
        cursor.close()

    @event.listens_for(engine, "begin")
    def _on_begin(conn: Connection) -> None:
        conn.exec_driver_sql("BEGIN IMMEDIATE" if immediate else "BEGIN")

    return engine
