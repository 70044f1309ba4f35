"""Database.commit_counter: what the SQLite event poll looks at before it reads any table."""

from __future__ import annotations

from sqlalchemy import text

from embank.service.storage.db import Database


def test_the_counter_moves_at_another_connections_commit_and_only_then(tmp_path):
    db = Database(f"sqlite:///{tmp_path / 'counted.db'}")
    db.migrate()
    counter = db.commit_counter()
    first = counter()
    assert counter() == first  # nothing committed meanwhile
    with db.read() as session:  # a read commits nothing
        session.execute(text("SELECT count(*) FROM sites")).scalar_one()
    assert counter() == first
    with db.write() as session:
        session.execute(text("CREATE TABLE counted (x INTEGER)"))
    after = counter()
    assert after != first
    assert counter() == after
    db.dispose()


def test_an_in_memory_database_counts_every_call():
    counter = Database("sqlite://").commit_counter()
    assert len({counter(), counter(), counter()}) == 3
