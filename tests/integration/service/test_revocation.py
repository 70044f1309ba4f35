"""Revocation ends open streams (service.watch.access): an SSE stream, or a long-poll waiting
on the short way or through the route, whose token is revoked meanwhile is closed within the
token cache time (an SSE stream with an ``unauthorized`` event, a long-poll with 401), where
before it kept delivering events, or waiting, for as long as it stayed open."""

from __future__ import annotations

import json
import socket
import threading
import time

import httpx
import psycopg
import pytest
from svc_helpers import PAD, make_site, ramp_map, start_server, upload

from tests.support.polling import wait_until
from tests.support.postgres import PG_ADMIN_DSN, database_name, terminate_backends

TOKEN_CACHE_S = 2.0  # Settings' default
SLACK_S = 1.5  # scheduling on a loaded machine
WAIT_S = 30  # a long-poll's own timeout: far longer than the bound


@pytest.fixture(scope="module", params=["sqlite", "postgres"])
def served(request, tmp_path_factory):
    if request.param == "sqlite":
        url = f"sqlite:///{tmp_path_factory.mktemp('revocation') / 'revoke.db'}"
    else:
        url = request.getfixturevalue("pg_url")
    server = start_server(url, token_cache_s=TOKEN_CACHE_S)
    yield server
    server.stop()


def _viewer(admin: httpx.Client, site: str) -> tuple[int, str]:
    r = admin.post("/v1/tokens", json={"role": "viewer", "sites": [site]})
    assert r.status_code == 201, r.text
    return r.json()["id"], r.json()["token"]


def _socket_client(served, secret: str, timeout_s: float) -> httpx.Client:
    return httpx.Client(
        base_url=served.url, headers={"Authorization": f"Bearer {secret}"}, timeout=timeout_s
    )


def test_an_sse_stream_ends_with_unauthorized_within_the_token_cache_time_of_its_revoke(
    served, site_name
):
    with served.client(served.admin_token) as admin:
        make_site(admin, site_name)
        token_id, secret = _viewer(admin, site_name)
        read_timeout_s = TOKEN_CACHE_S + SLACK_S + 2  # below the 15 s heartbeat
        with (
            _socket_client(served, secret, read_timeout_s) as viewer,
            viewer.stream("GET", f"/v1/sites/{site_name}/events") as stream,
        ):
            assert stream.status_code == 200
            lines = stream.iter_lines()
            assert next(lines) == "retry: 2000"
            assert upload(admin, site_name, ramp_map()).status_code == 201
            assert _until_event(lines) == "survey"  # the stream delivers
            assert admin.delete(f"/v1/tokens/{token_id}").status_code == 204
            revoked_at = time.monotonic()
            try:
                rest = list(lines)
            except httpx.ReadTimeout:
                pytest.fail(f"the stream was still open {read_timeout_s} s after the revoke")
            ended_s = time.monotonic() - revoked_at
    assert ended_s <= TOKEN_CACHE_S + SLACK_S, ended_s
    assert "event: unauthorized" in rest, rest
    data = json.loads(rest[rest.index("event: unauthorized") + 1].removeprefix("data: "))
    assert data["status"] == 401 and data["detail"] == "the token is unknown or revoked"
    assert not any(line.startswith("id: ") for line in rest)  # no event after the revoke


def _until_event(lines) -> str:
    for line in lines:
        if line.startswith("event: "):
            return line.removeprefix("event: ")
    raise AssertionError("the stream ended before an event")


@pytest.mark.parametrize(
    "timeout", [str(WAIT_S), f"{WAIT_S / 10:g}e1"], ids=["short-way", "route"]
)  # "3e1" is no plain number for the short way (service.watch.long_poll_path): the route's
def test_a_waiting_long_poll_answers_401_within_the_token_cache_time_of_its_revoke(
    served, site_name, timeout
):
    with served.client(served.admin_token) as admin:
        make_site(admin, site_name)
        assert upload(admin, site_name, ramp_map()).status_code == 201
        r = admin.post(f"/v1/sites/{site_name}/designs", json={"name": "d", "spec": {"pad": PAD}})
        design_id = r.json()["id"]
        token_id, secret = _viewer(admin, site_name)
        path = f"/v1/sites/{site_name}/designs/{design_id}/revisions"
        answered: dict = {}

        def long_poll() -> None:
            with _socket_client(served, secret, WAIT_S + 10) as viewer:
                assert viewer.get(path, params={"after": 1}).status_code == 200  # token valid
                answered["started"] = time.monotonic()
                answered["response"] = viewer.get(f"{path}?after=1&timeout={timeout}")
                answered["at"] = time.monotonic()

        waiter = threading.Thread(target=long_poll)
        waiter.start()
        hub = served.app.state.ctx.hub  # the long-poll waits (no revision 2 comes)
        assert wait_until(lambda: "started" in answered and hub.waiting >= 1, deadline_s=10)
        assert admin.delete(f"/v1/tokens/{token_id}").status_code == 204
        revoked_at = time.monotonic()
        waiter.join(WAIT_S + 15)
    response = answered["response"]
    assert answered["started"] < revoked_at
    assert response.status_code == 401, response.text
    assert response.headers["content-type"] == "application/problem+json"
    assert response.json()["detail"] == "the token is unknown or revoked"
    assert answered["at"] - revoked_at <= TOKEN_CACHE_S + SLACK_S


@pytest.fixture()
def pg_served(own_pg_url):
    server = start_server(own_pg_url, token_cache_s=TOKEN_CACHE_S)
    server.db_name = database_name(own_pg_url)
    yield server
    server.stop()


def test_an_sse_stream_outlives_a_database_outage_and_still_ends_at_a_revoke(pg_served, site_name):
    """The re-check puts itself off while the database is out of reach (the stream is not
    cut), and ends the stream once the database is back and the token revoked."""
    with pg_served.client(pg_served.admin_token) as admin:
        make_site(admin, site_name)
        token_id, secret = _viewer(admin, site_name)
        with socket.create_connection(("127.0.0.1", _port(pg_served.url)), timeout=10) as sse:
            sse.sendall(
                f"GET /v1/sites/{site_name}/events HTTP/1.1\r\nHost: x\r\n"
                f"Authorization: Bearer {secret}\r\n\r\n".encode()
            )
            assert b"retry: 2000" in _received_until(sse, b"retry: 2000", timeout_s=10)
            with psycopg.connect(PG_ADMIN_DSN, autocommit=True) as pg:
                pg.execute(f'ALTER DATABASE "{pg_served.db_name}" ALLOW_CONNECTIONS false')
                try:
                    terminate_backends(pg, pg_served.db_name)
                    # two re-checks fall in the outage: the stream stays open and silent
                    during = _received_until(sse, b"event: ", timeout_s=2 * TOKEN_CACHE_S)
                finally:
                    pg.execute(f'ALTER DATABASE "{pg_served.db_name}" ALLOW_CONNECTIONS true')
            uploaded = lambda: upload(admin, site_name, ramp_map()).status_code == 201  # noqa: E731
            assert wait_until(uploaded, deadline_s=15, poll_s=0.2)  # the database is back
            alive = _received_until(sse, b"event: survey", timeout_s=10)  # still streaming
            assert admin.delete(f"/v1/tokens/{token_id}").status_code == 204
            revoked_at = time.monotonic()
            after = _received_until(sse, b"event: unauthorized", timeout_s=10)
            ended_s = time.monotonic() - revoked_at
    assert during == b"" and b"event: survey" in alive
    assert b"event: unauthorized" in after
    assert ended_s <= TOKEN_CACHE_S + SLACK_S, ended_s


def _port(url: str) -> int:
    return int(url.rsplit(":", 1)[1])


def _received_until(sock: socket.socket, marker: bytes, *, timeout_s: float) -> bytes:
    """What sock receives until marker arrives, the peer closes or timeout_s passes."""
    data, deadline = b"", time.monotonic() + timeout_s
    while marker not in data and (left := deadline - time.monotonic()) > 0:
        sock.settimeout(left)
        try:
            chunk = sock.recv(65536)
        except TimeoutError:
            break
        if not chunk:
            break
        data += chunk
    return data
