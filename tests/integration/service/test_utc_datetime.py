"""storage.models.UtcDateTime: every datetime column stores UTC and reads back aware UTC, on a
real SQLite file and on PostgreSQL (whose answers come in the connection's time zone)."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta, timezone

import pytest
from sqlalchemy import DateTime, func, select, text
from sqlalchemy.exc import StatementError

from embank.service.storage import models
from embank.service.storage.db import Database

KOLKATA = timezone(timedelta(hours=5, minutes=30))
NOON_IN_KOLKATA = datetime(2024, 3, 1, 12, 0, tzinfo=KOLKATA)
SAME_IN_UTC = datetime(2024, 3, 1, 6, 30, tzinfo=UTC)


@pytest.fixture(params=["sqlite", "postgres"])
def db(request, tmp_path):
    url = (
        f"sqlite:///{tmp_path / 'utc.db'}"
        if request.param == "sqlite"
        else request.getfixturevalue("pg_url")
    )
    database = Database(url)
    database.migrate()
    yield database
    with database.write() as session:
        session.execute(text("DELETE FROM tokens"))
    database.dispose()


def _token(db: Database, created_at: datetime, sha: str = "a" * 64) -> int:
    with db.write() as session:
        row = models.Token(token_sha256=sha, role="viewer", sites=["*"], created_at=created_at)
        session.add(row)
        session.flush()
        return row.id


def test_every_datetime_column_is_utc_aware():
    columns = [c for t in models.Base.metadata.tables.values() for c in t.c]
    moments = [c for c in columns if isinstance(c.type, DateTime | models.UtcDateTime)]
    assert len(moments) == 13
    assert all(isinstance(c.type, models.UtcDateTime) for c in moments)


def test_a_moment_in_another_zone_reads_back_as_the_same_moment_in_utc(db):
    token_id = _token(db, NOON_IN_KOLKATA)
    with db.read() as session:
        if db.write_engine.dialect.name == "postgresql":  # answers would come at +05:30
            session.execute(text("SET TIME ZONE 'Asia/Kolkata'"))
        read = session.get(models.Token, token_id).created_at
        oldest = session.execute(select(func.min(models.Token.created_at))).scalar_one()
    assert read == SAME_IN_UTC and read.tzinfo is UTC
    assert oldest == SAME_IN_UTC and oldest.tzinfo is UTC


def test_the_default_now_reads_back_aware(db):
    before = datetime.now(UTC)
    token_id = _token(db, models.utcnow())
    with db.read() as session:
        read = session.get(models.Token, token_id).created_at
    assert read.tzinfo is UTC and before <= read <= datetime.now(UTC)


def test_sql_comparisons_compare_moments_whatever_zone_they_are_given_in(db):
    token_id = _token(db, NOON_IN_KOLKATA)
    just_after = datetime(2024, 3, 1, 1, 31, tzinfo=timezone(timedelta(hours=-5)))  # 06:31 UTC
    just_before = datetime(2024, 3, 1, 6, 29, tzinfo=UTC)
    with db.read() as session:

        def found(stmt) -> list[int]:
            return list(session.execute(stmt).scalars())

        assert found(select(models.Token.id).where(models.Token.created_at < just_after)) == [
            token_id
        ]
        assert found(select(models.Token.id).where(models.Token.created_at < just_before)) == []


def test_sqlite_keeps_the_utc_wall_time(tmp_path):
    db = Database(f"sqlite:///{tmp_path / 'wall.db'}")
    db.migrate()
    _token(db, NOON_IN_KOLKATA)
    with db.read() as session:
        stored = session.execute(text("SELECT created_at FROM tokens")).scalar_one()
    db.dispose()
    assert stored == "2024-03-01 06:30:00.000000"


def test_a_naive_datetime_is_refused_naming_it(db):
    with pytest.raises(StatementError, match="2024-03-01T12:00:00 has no time zone"):
        _token(db, datetime(2024, 3, 1, 12, 0))
