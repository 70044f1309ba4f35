"""Which database errors mean "the database is out of reach for now", not a bug.

A request that meets one is answered 503 with Retry-After (service.http.app), not 500: the
same request succeeds once the database is back. PostgreSQL: a connection terminated
(``pg_terminate_backend``, a restart, a network cut) or refused, a statement cancelled by the
server; any DBAPI error after which SQLAlchemy invalidated the connection; the pool empty for
its whole timeout. SQLite: the file locked or busy past the busy timeout, or not readable.
"""

from __future__ import annotations

from sqlalchemy import exc as sa

SQLITE_OUTAGES = ("database is locked", "database table is locked", "unable to open", "disk i/o")


def database_unavailable(error: BaseException) -> bool:
    """Whether error is the database being unreachable or locked (module docstring)."""
    if isinstance(error, sa.TimeoutError):  # no pooled connection within the pool's timeout
        return True
    if not isinstance(error, sa.DBAPIError):
        return False
    if error.connection_invalidated or isinstance(error, sa.InterfaceError):
        return True
    if not isinstance(error, sa.OperationalError):
        return False
    if type(error.orig).__module__.startswith("sqlite3"):
        message = str(error.orig).lower()
        return any(outage in message for outage in SQLITE_OUTAGES)
    return True  # PostgreSQL's OperationalError: connection, shutdown, cancel, lock timeout
