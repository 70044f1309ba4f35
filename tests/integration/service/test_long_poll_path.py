"""The long-poll short way (service.watch.long_poll_path) in the app: it answers what the
route would, refuses a revoked token once the token cache time has passed, and leaves every
request it cannot answer, errors included, to the app. Also, over a socket: an SSE stream
whose client leaves stops waiting (its disconnect is no longer checked at every event)."""

from __future__ import annotations

import json
import re
import socket
import time

import httpx
import pytest
from svc_helpers import PAD, make_site, ramp_map, start_server, upload

from tests.support.polling import wait_until

TOKEN_CACHE_S = 2.0  # Settings' default: a revoked token is refused within this


@pytest.fixture()
def db_url(request, tmp_path):
    """SQLite; PostgreSQL too where a test is parametrised with it (a wake-up by NOTIFY)."""
    if getattr(request, "param", "sqlite") == "sqlite":
        return f"sqlite:///{tmp_path / 'short.db'}"
    return request.getfixturevalue("pg_url")


@pytest.fixture()
def served(db_url):
    """A server whose token cache outlasts each test (the short way needs a cached token)."""
    server = start_server(db_url, token_cache_s=600.0)
    yield server
    server.stop()


def _answers(c: httpx.Client, way: str) -> float:
    """embank_long_poll_answers_total of the way ("short" or "app") from /metrics."""
    text = c.get("/metrics").text
    found = re.search(rf'^embank_long_poll_answers_total{{way="{way}"}} (\S+)$', text, re.M)
    return 0.0 if found is None else float(found.group(1))


def _site_with_two_revisions(c: httpx.Client, site: str) -> int:
    make_site(c, site)
    upload(c, site, ramp_map())
    design_id = c.post(
        f"/v1/sites/{site}/designs", json={"name": "d", "spec": {"pad": PAD}}
    ).json()["id"]
    assert upload(c, site, ramp_map(offset_m=0.5)).status_code == 201
    path = f"/v1/sites/{site}/designs/{design_id}/revisions"
    assert [r["number"] for r in c.get(path, params={"after": 1, "timeout": 20}).json()] == [2]
    return design_id


def test_a_cached_tokens_long_polls_take_the_short_way_and_answer_as_the_route(served, site_name):
    with served.client(served.admin_token) as c:
        design_id = _site_with_two_revisions(c, site_name)  # the token is in the cache now
        path = f"/v1/sites/{site_name}/designs/{design_id}/revisions"
        short_before, app_before = _answers(c, "short"), _answers(c, "app")
        long_poll = c.get(path, params={"after": 0, "timeout": 5})
        both = c.get(path, params={"after": 0, "timeout": 5, "limit": 1})
        none_newer = c.get(path, params={"after": 2, "timeout": 0.2})
        listed = c.get(path, params={"after": 0})  # no timeout: the route
        one = [c.get(f"{path}/{n}").json() for n in (1, 2)]  # FastAPI's response_model
        short, app = _answers(c, "short") - short_before, _answers(c, "app") - app_before
    assert (short, app) == (3.0, 0.0)
    assert long_poll.status_code == 200 and long_poll.headers["content-type"] == "application/json"
    assert long_poll.headers["x-request-id"]  # the outer middleware still runs
    assert long_poll.content == listed.content and json.loads(long_poll.content) == one
    assert both.json() == one[:1]
    assert none_newer.status_code == 200 and none_newer.content == b"[]"


@pytest.mark.parametrize("db_url", ["sqlite", "postgres"], indirect=True)
def test_a_long_poll_that_wakes_on_a_revision_answers_it_the_short_way(served, site_name):
    with served.client(served.admin_token) as c:
        design_id = _site_with_two_revisions(c, site_name)
        path = f"/v1/sites/{site_name}/designs/{design_id}/revisions"
        short_before = _answers(c, "short")
        with served.client(served.admin_token) as poller:
            sock = poller.build_request("GET", path, params={"after": 2, "timeout": 20})
            started = time.monotonic()
            assert upload(c, site_name, ramp_map(offset_m=1.0)).status_code == 201
            answer = poller.send(sock)
        assert [r["number"] for r in answer.json()] == [3] and time.monotonic() - started < 20
        assert _answers(c, "short") - short_before == 1.0


def test_a_revoked_token_is_refused_once_the_token_cache_time_has_passed(db_url, site_name):
    served = start_server(db_url, token_cache_s=TOKEN_CACHE_S)
    try:
        _revoked_token_is_refused(served, site_name)
    finally:
        served.stop()


def _revoked_token_is_refused(served, site_name: str) -> None:
    with served.client(served.admin_token) as c:
        design_id = _site_with_two_revisions(c, site_name)
        made = c.post("/v1/tokens", json={"role": "viewer", "sites": [site_name]}).json()
        path = f"/v1/sites/{site_name}/designs/{design_id}/revisions"
        viewer = {"Authorization": f"Bearer {made['token']}"}
        params = {"after": 2, "timeout": 0.05}
        assert c.get(path, params=params, headers=viewer).content == b"[]"  # cached from here
        short_before = _answers(c, "short")
        assert c.get(path, params=params, headers=viewer).content == b"[]"
        assert _answers(c, "short") - short_before == 1.0
        assert c.delete(f"/v1/tokens/{made['id']}").status_code == 204
        time.sleep(TOKEN_CACHE_S + 0.2)
        refused = c.get(path, params=params, headers=viewer)
    assert refused.status_code == 401
    assert refused.headers["content-type"] == "application/problem+json"
    assert refused.json()["detail"] == "the token is unknown or revoked"


def test_requests_the_short_way_cannot_answer_get_the_routes_problems(served, site_name):
    admin = {"Authorization": f"Bearer {served.admin_token}"}
    with served.client(served.admin_token) as c, served.client() as anonymous:
        design_id = _site_with_two_revisions(c, site_name)
        make_site(c, f"{site_name}-other")
        scoped = c.post("/v1/tokens", json={"role": "viewer", "sites": [f"{site_name}-other"]})
        other = {"Authorization": f"Bearer {scoped.json()['token']}"}
        c.get(f"/v1/sites/{site_name}-other", headers=other)  # the scoped token in the cache
        path = f"/v1/sites/{site_name}/designs/{design_id}/revisions"
        cases = {
            "after=-1&timeout=5": (422, "validation", admin),
            "after=1&timeout=61": (422, "validation", admin),
            "after=1&timeout=5&limit=0": (422, "validation", admin),
            "after=1&timeout=5": (403, "forbidden", other),
        }
        got = {q: c.get(f"{path}?{q}", headers=h) for q, (_, _, h) in cases.items()}
        cases["after=1&timeout=0.1"] = (401, "unauthorized", {})
        got["after=1&timeout=0.1"] = anonymous.get(f"{path}?after=1&timeout=0.1")
        missing_design = c.get(
            f"/v1/sites/{site_name}/designs/{design_id + 1000}/revisions?after=0&timeout=5"
        )
        missing_site = c.get(f"/v1/sites/{site_name}-none/designs/1/revisions?after=0&timeout=5")
    for query, (status, slug, _) in cases.items():
        r = got[query]
        assert (r.status_code, r.headers["content-type"]) == (status, "application/problem+json")
        assert r.json()["type"].endswith("/" + slug), (query, r.json())
    assert missing_design.status_code == 404
    assert missing_design.json()["detail"] == (
        f"design {design_id + 1000} does not exist on site {site_name!r}"
    )
    assert missing_site.status_code == 404
    assert missing_site.json()["detail"] == f"site '{site_name}-none' does not exist"


def test_an_sse_stream_whose_client_leaves_stops_waiting(served, site_name):
    with served.client(served.admin_token) as c:
        make_site(c, site_name)
    hub = served.app.state.ctx.hub
    host, port = served.url.removeprefix("http://").split(":")  # a socket: its client leaves
    clients = []
    for _ in range(3):
        sock = socket.create_connection((host, int(port)))
        sock.sendall(
            f"GET /v1/sites/{site_name}/events HTTP/1.1\r\nHost: {host}\r\n"
            f"Authorization: Bearer {served.admin_token}\r\n\r\n".encode()
        )
        assert b"retry: 2000" in _read_until(sock, b"retry: 2000")
        clients.append(sock)
    assert wait_until(lambda: hub.waiting >= 3, poll_s=0.02), hub.waiting
    for sock in clients:
        sock.close()
    assert wait_until(lambda: hub.waiting == 0, poll_s=0.02), hub.waiting


def _read_until(sock: socket.socket, marker: bytes) -> bytes:
    got = b""
    sock.settimeout(10)
    while marker not in got:
        chunk = sock.recv(4096)
        assert chunk, got
        got += chunk
    return got


def test_long_polls_take_the_short_way_after_the_tokens_cache_entry_expired(db_url, site_name):
    """An expired entry is looked up again by the short way itself (the route's dependency):
    the long-polls that ask just then are not sent through the whole app."""
    served = start_server(db_url, token_cache_s=0.1)
    try:
        with served.client(served.admin_token) as c:
            design_id = _site_with_two_revisions(c, site_name)
            path = f"/v1/sites/{site_name}/designs/{design_id}/revisions"
            short_before, app_before = _answers(c, "short"), _answers(c, "app")
            answers = []
            for _ in range(3):
                time.sleep(0.2)  # past the token's cache entry
                answers.append(c.get(path, params={"after": 2, "timeout": 0.05}).content)
            short, app = _answers(c, "short") - short_before, _answers(c, "app") - app_before
    finally:
        served.stop()
    assert answers == [b"[]"] * 3
    assert (short, app) == (3.0, 0.0)
