"""The designer's client pages through every revision and survey, and its event iterator
comes back after a dropped stream (the events after the last one it received, none twice)
or raises; it never ends silently. Against the app on a real loopback socket."""

from __future__ import annotations

import contextlib
import socket
import threading

import httpx
import pytest
from sqlalchemy import select
from svc_helpers import PAD, make_site, ramp_map, upload

from embank.clients.design_client import PAGE_SIZE, DesignClient
from embank.clients.errors import ApiError, ServiceUnreachableError
from embank.service.storage import models

REVISIONS = 250
SURVEYS = 250
EVENTS = 12


@pytest.fixture()
def design(server, admin, site_name):
    """A pad design with REVISIONS revisions: its first, made by the service, and copies of it
    numbered 2 .. REVISIONS written to its database (the listing is what is tested, not the
    making): (site, design id)."""
    make_site(admin, site_name)
    assert upload(admin, site_name, ramp_map()).status_code == 201
    r = admin.post(f"/v1/sites/{site_name}/designs", json={"name": "d", "spec": {"pad": PAD}})
    design_id = r.json()["id"]
    columns = [c.key for c in models.Revision.__table__.columns if c.key not in ("id", "number")]
    with server.app.state.ctx.db.write() as session:
        first = session.execute(
            select(models.Revision).where(models.Revision.design_id == design_id)
        ).scalar_one()
        values = {key: getattr(first, key) for key in columns}
        session.add_all(models.Revision(**values, number=n) for n in range(2, REVISIONS + 1))
        session.get(models.Design, design_id).last_number = REVISIONS
    server.app.state.ctx.hub.poke()  # as a new event would: the cached latest number goes
    return site_name, design_id


@pytest.fixture()
def surveyed(server, admin, site_name):
    """A site of SURVEYS surveys: its first, uploaded, and copies of it written to the database:
    (site, survey ids in order)."""
    make_site(admin, site_name)
    first_id = upload(admin, site_name, ramp_map()).json()["id"]
    columns = [c.key for c in models.Survey.__table__.columns if c.key != "id"]
    with server.app.state.ctx.db.write() as session:
        first = session.get(models.Survey, first_id)
        values = {key: getattr(first, key) for key in columns}
        copies = [models.Survey(**values) for _ in range(SURVEYS - 1)]
        session.add_all(copies)
        session.flush()
        ids = [first_id, *(c.id for c in copies)]
    return site_name, ids


@pytest.fixture()
def announced(admin, site_name):
    """A site of EVENTS uploaded surveys, a survey event each: (site, survey ids)."""
    make_site(admin, site_name)
    ids = []
    for k in range(EVENTS):
        r = upload(admin, site_name, ramp_map(offset_m=0.001 * k))
        assert r.status_code == 201, r.text
        ids.append(r.json()["id"])
    return site_name, ids


def test_revisions_lists_all_250_revisions_in_order(server, design):
    site, design_id = design
    assert REVISIONS > 2 * PAGE_SIZE  # three pages, the last one short
    with DesignClient(server.url, server.admin_token) as client:
        numbers = [r.number for r in client.revisions(site, design_id)]
    assert numbers == list(range(1, REVISIONS + 1))


def test_surveys_lists_all_250_surveys_in_order(server, admin, surveyed):
    site, ids = surveyed
    with DesignClient(server.url, server.admin_token) as client:
        assert [s.id for s in client.surveys(site)] == ids
    newest = admin.get(f"/v1/sites/{site}/surveys", params={"limit": 3}).json()
    assert [s["id"] for s in newest] == ids[-3:]  # without `after`: the newest, as before
    page = admin.get(f"/v1/sites/{site}/surveys", params={"after": ids[9], "limit": 2})
    assert [s["id"] for s in page.json()] == ids[10:12]


class CuttingProxy:
    """A loopback TCP proxy that closes each connection once `cut_after` bytes of the
    answer went through (the first connection only, or every one with every_time)."""

    def __init__(self, target: str, cut_after: int, *, every_time: bool = False):
        host, port = target.removeprefix("http://").split(":")
        self.target = (host, int(port))
        self.cut_after, self.every_time = cut_after, every_time
        self.listener = socket.create_server(("127.0.0.1", 0))
        self.url = f"http://127.0.0.1:{self.listener.getsockname()[1]}"
        self.connections = 0
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        while True:
            try:
                downstream, _ = self.listener.accept()
            except OSError:
                return
            self.connections += 1
            cut = self.every_time or self.connections == 1
            upstream = socket.create_connection(self.target)
            threading.Thread(
                target=self._pipe, args=(downstream, upstream, None), daemon=True
            ).start()
            limit = self.cut_after if cut else None
            threading.Thread(
                target=self._pipe, args=(upstream, downstream, limit), daemon=True
            ).start()

    @staticmethod
    def _pipe(src: socket.socket, dst: socket.socket, limit: int | None) -> None:
        sent = 0
        try:
            while data := src.recv(65536 if limit is None else max(1, limit - sent)):
                dst.sendall(data)
                sent += len(data)
                if limit is not None and sent >= limit:
                    break
        except OSError:
            pass
        for s in (src, dst):
            with contextlib.suppress(OSError):
                s.shutdown(socket.SHUT_RDWR)
            s.close()

    def close(self) -> None:
        self.listener.close()


def _event_ids(server, site: str) -> list[int]:
    with DesignClient(server.url, server.admin_token) as client:
        return [e.id for e in client.events(site, after=0, timeout_s=1.0)]


def _stream_bytes(server, site: str) -> int:
    """The bytes of the site's whole event stream, its head included, as sent on a socket."""
    url = f"{server.url}/v1/sites/{site}/events"
    headers = {"Authorization": f"Bearer {server.admin_token}"}
    with httpx.stream("GET", url, params={"after": 0, "max_events": EVENTS}, headers=headers) as r:
        head = sum(len(k) + len(v) + 4 for k, v in r.headers.raw) + 20
        return head + sum(len(chunk) for chunk in r.iter_raw())


def test_events_come_back_after_a_dropped_stream_with_none_lost_or_twice(server, announced):
    site, _ = announced
    every = _event_ids(server, site)
    assert len(every) == EVENTS
    proxy = CuttingProxy(server.url, cut_after=_stream_bytes(server, site) // 2)  # mid-way
    try:
        with DesignClient(proxy.url, server.admin_token) as client:
            got = [e.id for e in client.events(site, after=0, timeout_s=3.0)]
    finally:
        proxy.close()
    assert proxy.connections >= 2
    assert got == every


def test_events_raise_when_the_stream_keeps_dropping(server, announced):
    site, _ = announced
    proxy = CuttingProxy(server.url, cut_after=300, every_time=True)
    try:
        with (
            DesignClient(proxy.url, server.admin_token) as client,
            pytest.raises(ServiceUnreachableError),
        ):
            for _ in client.events(site, after=0, reconnects=2):
                pass
    finally:
        proxy.close()
    assert proxy.connections == 3  # the first and two reconnections


def test_events_raise_the_refusal_once_the_token_is_revoked(server, admin, announced):
    site, _ = announced
    made = admin.post("/v1/tokens", json={"role": "viewer", "sites": [site]}).json()
    with DesignClient(server.url, made["token"]) as client:
        stream = client.events(site, after=0)
        assert next(stream).id is not None
        assert admin.delete(f"/v1/tokens/{made['id']}").status_code == 204
        with pytest.raises(ApiError) as refused:
            for _ in stream:
                pass
    assert refused.value.status == 401
