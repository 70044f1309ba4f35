"""Revocation ends open streams (service.watch.access): an SSE stream, or a long-poll waiting
on the short way or through the route, whose token is revoked meanwhile is closed within the
token cache time (an SSE stream with an ``unauthorized`` event, a long-poll with 401), where
before it kept delivering events, or waiting, for as long as it stayed open."""

from __future__ import annotations

import json
import threading
import time

import httpx
import pytest
from svc_helpers import PAD, make_site, ramp_map, start_server, upload

from tests.support.polling import wait_until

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
