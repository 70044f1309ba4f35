"""Event fan-out: a process reads new events once per wake-up for all its SSE streams and
long-polls (service.watch.feed), not once per client."""

from __future__ import annotations

import threading
import time

import httpx
import pytest
from sqlalchemy import event
from svc_helpers import PAD, make_site, ramp_map, start_server, upload

STREAMS = 40
POLLS = 20


@pytest.fixture(params=["sqlite", "postgres"])
def served(request, tmp_path):
    url = (
        f"sqlite:///{tmp_path / 'fanout.db'}"
        if request.param == "sqlite"
        else request.getfixturevalue("pg_url")
    )
    server = start_server(url)
    yield server
    server.stop()


class EventReads:
    """Counts the statements that read rows of the events table, on the server's real engine."""

    def __init__(self, engine):
        self.count = 0
        self._lock = threading.Lock()
        event.listen(engine, "before_cursor_execute", self._seen)
        self._engine = engine

    def _seen(self, conn, cursor, statement, parameters, context, executemany):
        # rows of events; not the SQLite poll of max(events.id), whatever the clients
        if "FROM events" in statement and "max(events.id)" not in statement:
            with self._lock:
                self.count += 1

    def close(self):
        event.remove(self._engine, "before_cursor_execute", self._seen)


def _site_with_design(c: httpx.Client, site_name: str) -> int:
    """A site with one survey and a design (its revision 1): the design's id."""
    make_site(c, site_name)
    upload(c, site_name, ramp_map())
    r = c.post(f"/v1/sites/{site_name}/designs", json={"name": "d", "spec": {"pad": PAD}})
    return r.json()["id"]


def test_one_upload_reaches_every_stream_and_long_poll_with_a_few_reads(served, site_name):
    with served.client(served.admin_token) as c:
        design_id = _site_with_design(c, site_name)
    connected = threading.Barrier(STREAMS + POLLS + 1, timeout=30)
    got: list[str] = []
    lock = threading.Lock()

    def stream() -> None:
        with (
            served.client(served.admin_token) as c,
            c.stream("GET", f"/v1/sites/{site_name}/events", params={"max_events": 1}) as r,
        ):
            lines = r.iter_lines()
            assert next(lines) == "retry: 2000"
            connected.wait()
            kinds = [line for line in lines if line.startswith("event:")]
        with lock:
            got.extend(kinds)

    def poll() -> None:
        with served.client(served.admin_token) as c:
            connected.wait()  # the long-poll starts now; the upload waits for none of them
            r = c.get(
                f"/v1/sites/{site_name}/designs/{design_id}/revisions",
                params={"after": 1, "timeout": 20},
            )
        with lock:
            got.extend(f"revision {rev['number']}" for rev in r.json())

    threads = [threading.Thread(target=stream) for _ in range(STREAMS)]
    threads += [threading.Thread(target=poll) for _ in range(POLLS)]
    for t in threads:
        t.start()
    connected.wait()
    reads = EventReads(served.app.state.ctx.db.read_engine)
    try:
        with served.client(served.admin_token) as c:
            assert upload(c, site_name, ramp_map(offset_m=0.5)).status_code == 201
        for t in threads:
            t.join(timeout=30)
    finally:
        reads.close()
    assert sorted(got) == ["event: survey"] * STREAMS + ["revision 2"] * POLLS
    # one feed refresh per wake-up of the listener (survey, revision, progress events), and
    # one table read per long-poll answer, but no read per stream
    assert reads.count < 10, reads.count


class TableReads(EventReads):
    """Counts the statements that read the designs table (the long-poll's "anything new?")."""

    def _seen(self, conn, cursor, statement, parameters, context, executemany):
        if "FROM designs" in statement:
            with self._lock:
                self.count += 1


def test_long_polls_that_poll_again_after_a_revision_read_the_table_once(served, site_name):
    """After a revision every long-poll asks again with after = its number: the first answer
    from the table goes in the process's latest-number cache, the others are served from it."""
    with served.client(served.admin_token) as c:
        design_id = _site_with_design(c, site_name)
        path = f"/v1/sites/{site_name}/designs/{design_id}/revisions"
        upload(c, site_name, ramp_map(offset_m=0.5))
        assert [r["number"] for r in c.get(path, params={"after": 1, "timeout": 20}).json()] == [2]
        reads = TableReads(served.app.state.ctx.db.read_engine)
        try:
            answers = [
                c.get(path, params={"after": 2, "timeout": 0.05}).json() for _ in range(POLLS)
            ]
        finally:
            reads.close()
    assert answers == [[]] * POLLS
    assert reads.count <= 1, reads.count


def test_one_commit_of_several_events_wakes_the_waiters_once_on_postgres(pg_url, site_name):
    """NOTIFYs of one commit arrive together: one feed refresh and one wake-up for all."""
    from embank.service.storage.event_payloads import SpecEvent
    from embank.service.storage.events import add_event, lock_site

    server = start_server(pg_url)
    try:
        with server.client(server.admin_token) as c:
            site_id = make_site(c, site_name)["id"]
            hub = server.app.state.ctx.hub
            got: list[str] = []
            opened = threading.Event()

            def stream() -> None:
                with c.stream(
                    "GET", f"/v1/sites/{site_name}/events", params={"max_events": 3}
                ) as r:
                    lines = r.iter_lines()
                    assert next(lines) == "retry: 2000"
                    opened.set()
                    got.extend(line for line in lines if line.startswith("event:"))

            listener = threading.Thread(target=stream)
            listener.start()
            assert opened.wait(timeout=20)
            before = hub.version
            with server.app.state.ctx.db.write() as session:
                lock_site(session, site_id)
                for n in range(3):
                    add_event(session, site_id, SpecEvent(site_name, n, ("name",), (), False))
            listener.join(timeout=20)
            time.sleep(0.5)  # any later wake-up of the same commit would count now
        assert got == ["event: spec"] * 3
        assert hub.version - before == 1
    finally:
        server.stop()
