"""A 5xx from any writing route leaves the database as it was (issue 16 item 6).

The app in process (no job workers, so only the request writes) on SQLite and PostgreSQL.
For each writing route a fault is injected at every write step of the request in turn: the
k-th ORM flush that writes rows raises (k = 1 .. the flushes a clean request makes), and
separately the answer's view raises. Every answer that is a 500
(problem+json, the injected bug) must leave every table row for row as it was; a fault the
job path absorbs (a revision's store inside a job: the job is handed back to the workers)
answers 2xx and must leave its job pending. After the faults the clean request succeeds.
Finally no request holds a write transaction while a revision is computed: an upload to
another site is answered while a design's revision 1 is held in its compute.
"""

from __future__ import annotations

import threading
import uuid

import httpx
import pytest
from sqlalchemy import event, select
from sqlalchemy.orm import Session
from svc_helpers import FRAME, PAD, make_site, ramp_map, start_server, upload

from embank.service.auth import create_token
from embank.service.storage import models
from embank.service.storage.db import Database


class InjectedFault(RuntimeError):
    """The bug a test puts in a request."""


class FlushFaults:
    """Raises InjectedFault at the k-th flush that writes rows in the server (while armed;
    the test's own set-up writes are not counted); counts them."""

    def __init__(self):
        self.fail_at: int | None = None
        self.count = 0
        self._test_thread = threading.get_ident()

    def arm(self, fail_at: int | None) -> None:
        self.fail_at, self.count = fail_at, 0

    def __call__(self, session, flush_context) -> None:
        if threading.get_ident() == self._test_thread:
            return
        if not (session.new or session.dirty or session.deleted):
            return
        self.count += 1
        if self.fail_at is not None and self.count == self.fail_at:
            raise InjectedFault(f"injected at write flush {self.count}")


@pytest.fixture()
def server(own_db_url):
    running = start_server(own_db_url, workers=0, decode_processes=0)
    running.db = Database(own_db_url)
    yield running
    running.stop()
    running.db.dispose()


@pytest.fixture()
def faults():
    hook = FlushFaults()
    event.listen(Session, "after_flush", hook)
    yield hook
    event.remove(Session, "after_flush", hook)


def snapshot(db: Database) -> dict[str, list[tuple]]:
    """Every row of every table, by primary key."""
    rows = {}
    with db.read() as session:
        for table in models.Base.metadata.sorted_tables:
            stmt = select(table).order_by(*table.primary_key.columns)
            rows[table.name] = [tuple(r) for r in session.execute(stmt)]
    return rows


def _client(server) -> httpx.Client:
    return server.client(server.admin_token)


def _unique(prefix: str) -> str:
    return f"{prefix}-{uuid.uuid4().hex[:8]}"


def _machine() -> str:
    return f"m_{uuid.uuid4().hex[:8]}"


def _site_with_survey(c: httpx.Client, prefix: str) -> str:
    site = _unique(prefix)
    make_site(c, site)
    assert upload(c, site, ramp_map()).is_success
    return site


def _site_with_design(c: httpx.Client) -> tuple[str, int]:
    site = _site_with_survey(c, "site")
    r = c.post(f"/v1/sites/{site}/designs", json={"name": "d", "spec": {"pad": PAD}})
    assert r.status_code == 201, r.text
    return site, r.json()["id"]


def _requests(server, c: httpx.Client) -> dict:
    """route -> a function that prepares a fresh, valid request of it and returns its sender
    (what the preparation writes is not the request's)."""
    site, design_id = _site_with_design(c)
    assert c.post(
        f"/v1/sites/{site}/machines",
        json={"name": "heap", "ros_namespace": "/heap", "design_id": design_id},
    ).is_success
    offsets = iter(range(1, 1000))

    def revoke():
        token_id, _ = create_token(server.db, role="viewer", sites=[site])
        return lambda: c.delete(f"/v1/tokens/{token_id}")

    def new_pad():  # a spec change: a job, its revision, the spec event
        width = 5.0 - next(offsets) / 1000
        pad = {**PAD, "max_x_m": width}
        return lambda: c.patch(
            f"/v1/sites/{site}/designs/{design_id}",
            json={"name": _unique("n"), "spec": {"pad": pad}},
        )

    sends = {
        "POST /tokens": lambda: c.post("/v1/tokens", json={"role": "viewer", "sites": [site]}),
        "POST /sites": lambda: c.post("/v1/sites", json={"name": _unique("s"), "frame": FRAME}),
        "POST /surveys": lambda: upload(c, site, ramp_map(offset_m=next(offsets) / 100)),
        "POST /designs": lambda: c.post(
            f"/v1/sites/{site}/designs", json={"name": _unique("d"), "spec": {"pad": PAD}}
        ),
        "PATCH /designs/{id} name": lambda: c.patch(
            f"/v1/sites/{site}/designs/{design_id}", json={"name": _unique("n")}
        ),
        "POST /machines": lambda: c.post(
            f"/v1/sites/{site}/machines",
            json={
                "name": _machine(),
                "ros_namespace": f"/{_machine()}",
                "design_id": design_id,
            },
        ),
        "POST /machines/{name}/poses": lambda: c.post(
            f"/v1/sites/{site}/machines/heap/poses",
            json={"x_m": 1.0, "y_m": 2.0, "heading_rad": 0.5},
        ),
    }
    prepared = {"DELETE /tokens/{id}": revoke, "PATCH /designs/{id} spec": new_pad}
    return {route: (lambda send=send: send) for route, send in sends.items()} | prepared


def _assert_internal_error(r: httpx.Response) -> None:
    assert r.status_code == 500, r.text
    assert r.headers["content-type"] == "application/problem+json"
    assert r.json()["detail"] == "InjectedFault: the server failed on this request"


def _run_jobs(server) -> None:
    while server.app.state.worker.run_once():
        pass


def _pending_jobs(db: Database) -> int:
    with db.read() as session:
        return len(
            session.execute(select(models.Job.id).where(models.Job.state == "pending")).all()
        )


def test_a_fault_at_any_write_step_of_any_route_leaves_every_row_as_it_was(server, faults):
    with _client(server) as c:
        requests = _requests(server, c)
        for route, prepare in requests.items():
            faults.arm(None)
            assert prepare()().is_success, route
            steps = faults.count
            _run_jobs(server)
            assert steps >= 1, route
            answered_500 = 0
            for k in range(1, steps + 1):
                send = prepare()
                before = snapshot(server.db)
                pending = _pending_jobs(server.db)
                faults.arm(k)
                r = send()
                faults.arm(None)
                if r.status_code == 500:
                    _assert_internal_error(r)
                    assert snapshot(server.db) == before, f"{route}, fault at write {k}"
                    answered_500 += 1
                else:  # absorbed by the job path: the revision is the workers' to redo
                    assert r.is_success, (route, k, r.text)
                    assert _pending_jobs(server.db) == pending + 1, (route, k)
                _run_jobs(server)  # the next request finds no job of its design pending
            assert answered_500 >= 1, route
            send = prepare()
            before = snapshot(server.db)
            assert send().is_success, route  # later requests work
            assert snapshot(server.db) != before, route


VIEWS = {
    "POST /sites": "embank.service.http.routes.sites.site_public",
    "POST /surveys": "embank.service.http.routes.surveys.survey_public",
    "POST /designs": "embank.service.http.routes.designs.design_public",
    "PATCH /designs/{id} name": "embank.service.http.routes.designs.design_public",
    "PATCH /designs/{id} spec": "embank.service.http.routes.designs.design_public",
    "POST /machines": "embank.service.ros.machines.machine_public",
}


def test_a_fault_making_the_answer_after_the_writes_leaves_every_row_as_it_was(server, monkeypatch):
    """The view is the last step of a request: after a new design's revision 1 and a spec
    change's revision were committed, so this checks their undo (service.pipeline.undo)."""

    def broken(*args, **kwargs):
        raise InjectedFault("injected in the view")

    with _client(server) as c:
        requests = _requests(server, c)
        for route, target in VIEWS.items():
            send = requests[route]()
            before = snapshot(server.db)
            with monkeypatch.context() as patch:
                patch.setattr(target, broken)
                r = send()
            _assert_internal_error(r)
            assert snapshot(server.db) == before, route
            assert requests[route]()().is_success, route


def test_a_failing_wake_up_after_the_commit_does_not_turn_a_stored_survey_into_a_500(
    server, monkeypatch
):
    with _client(server) as c:
        site, _ = _site_with_design(c)
        hub = server.app.state.ctx.hub

        def broken():
            raise InjectedFault("injected after the commit")

        monkeypatch.setattr(hub, "poke", broken)
        r = upload(c, site, ramp_map(offset_m=0.5))
        assert r.status_code == 201, r.text
        assert c.get(f"/v1/sites/{site}/surveys/{r.json()['id']}").status_code == 200


def test_an_upload_to_another_site_is_answered_while_a_revision_1_computes(server, monkeypatch):
    """No request holds SQLite's write lock (or a PostgreSQL row lock of another site)
    while it computes: revision 1 of a new design is held in its compute until the upload
    to another site has been answered."""
    engine = server.app.state.ctx.engine
    computing, release = threading.Event(), threading.Event()
    compute = engine.compute

    def held_compute(*args, **kwargs):
        computing.set()
        assert release.wait(30)
        return compute(*args, **kwargs)

    monkeypatch.setattr(engine, "compute", held_compute)
    with _client(server) as c:
        site = _site_with_survey(c, "held")
        other = _unique("other")
        make_site(c, other)
        answer: dict = {}
        creating = threading.Thread(
            target=lambda: answer.update(
                r=c.post(f"/v1/sites/{site}/designs", json={"name": "d", "spec": {"pad": PAD}})
            )
        )
        creating.start()
        try:
            assert computing.wait(30)
            other_upload = upload(c, other, ramp_map())
            assert other_upload.status_code == 201, other_upload.text
            assert not release.is_set() and creating.is_alive()  # still computing
        finally:
            release.set()
            creating.join(30)
        assert answer["r"].status_code == 201, answer["r"].text
