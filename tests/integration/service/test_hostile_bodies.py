"""Hostile bodies (issue 27, items 1, 2 and 7): limits before work.

A real `embank serve` under RLIMIT_AS (hostile_server) gets Hops bodies nested 100 k deep,
out-of-range ids, a bogus source, bodies declared far over their route's limit, bodies
without a valid token (Hops' token window included) and a multipart of a million parts.
Each must get its exact 4xx problem+json naming the limit, in bounded time, while a
HealthPoller sees /healthz never slower than 0.5 s and the peak RSS (VmHWM, reset per
case) stays under 300 MiB above what it was; nothing of them is stored. Routing that needs
no real process is tested on the in-process `server` below. The real process runs on SQLite:
the limits act before any row is read, the same on either database (PostgreSQL under the
memory limit: test_hostile_corpus.py).
"""

from __future__ import annotations

import json
import socket
import time
from concurrent.futures import ThreadPoolExecutor

import httpx
import numpy as np
import pytest
from fastapi.routing import APIRoute
from hostile_server import HealthPoller, client_of, serve_hostile
from svc_helpers import make_site, npy_bytes

from embank.schemas.hops import solve_request
from embank.schemas.service import MAX_ID
from embank.service.http.bodies import BodyRoute
from embank.service.http.limits import body_limit
from embank.service.settings import Settings
from tests.support.polling import wait_until

SITE = "bodies"
HOPS_MAX = 4 * 1024 * 1024  # Settings().hops_max_bytes
WINDOW = 64 * 1024  # Settings().hops_token_window_bytes
MAX_RSS_GROWTH_MIB = 300
MAX_HEALTH_S = 0.5


@pytest.fixture(params=["sqlite"])
def served(request, tmp_path):
    yield from serve_hostile(request, tmp_path)


def raw(port: int, head: str, body: bytes = b"", *, timeout_s: float = 10.0) -> httpx.Response:
    """Send a request head and the first bytes of its body on a socket of its own; the
    reply, read up to its Content-Length (the rest of a declared body is never sent)."""
    with socket.create_connection(("127.0.0.1", port), timeout=timeout_s) as s:
        s.sendall(f"{head}Host: x\r\n\r\n".encode() + body)
        data = b""
        while b"\r\n\r\n" not in data and (chunk := s.recv(65536)):
            data += chunk
        head_bytes, _, content = data.partition(b"\r\n\r\n")
        lines = head_bytes.decode("latin-1").split("\r\n")
        headers = [tuple(h.split(": ", 1)) for h in lines[1:]]
        length = int(dict((k.lower(), v) for k, v in headers).get("content-length", 0))
        while len(content) < length and (chunk := s.recv(65536)):
            content += chunk
    return httpx.Response(int(lines[0].split()[1]), headers=headers, content=content)


def _hops(pointer: str, token: str | None, **inputs) -> dict:
    given = {"token": ("Text", [token])} if token else {}
    return solve_request(pointer, given | inputs)


def _nested_after(document: dict, depth: int) -> bytes:
    """document's JSON with a last member nested depth levels deep."""
    return (json.dumps(document)[:-1] + ', "pad": ' + "[" * depth + "]" * depth + "}").encode()


def _multipart(parts: int, *, header_bytes: int = 0) -> tuple[bytes, str]:
    """A multipart body of parts empty fields (the first one's header padded), and its type."""
    boundary = "b" * 16
    pad = "; x=" + "y" * header_bytes if header_bytes else ""
    first = f'--{boundary}\r\nContent-Disposition: form-data; name="a"{pad}\r\n\r\n\r\n'
    part = f'--{boundary}\r\nContent-Disposition: form-data; name="a"\r\n\r\n\r\n'.encode()
    body = first.encode() + part * (parts - 1) + f"--{boundary}--\r\n".encode()
    return body, f"multipart/form-data; boundary={boundary}"


def _at_once(n: int, send):
    """n of send at once; the first reply once all are alike."""
    with ThreadPoolExecutor(n) as pool:
        replies = list(pool.map(lambda _: send(), range(n)))
    assert len({(r.status_code, r.json()["detail"]) for r in replies}) == 1, replies
    return replies[0]


def _cases(served, plain: httpx.Client, admin: httpx.Client) -> list[tuple]:
    """(name, request, status, phrase of the detail, time limit in s)."""
    port, token = served.port, served.token
    latest = {"site": ("Text", [SITE]), "design": ("Integer", [1])}
    deep_hops = _nested_after(_hops("/hops/latest_revision", token, **latest), 100_000)
    deep_untokened = _nested_after(_hops("/hops/latest_revision", None, **latest), 100_000)
    deep_data = _hops("/hops/latest_revision", token, site=("Text", [SITE]))
    deep_data["values"].append(
        {"ParamName": "design", "InnerTree": {"{0}": [{"type": "System.Int32",
                                                       "data": "[" * 100_000 + "]" * 100_000}]}}
    )  # fmt: skip
    untokened_4mb = b'{"pointer": "/hops/embankment", "values": [' + b" " * (2 * WINDOW)
    parts, multipart = _multipart(1_000_000)
    header, multipart_header = _multipart(2, header_bytes=1_000_000)
    solve = "/solve"
    return [
        ("Hops nested 100 k deep, no token", lambda: plain.post(solve, content=deep_untokened),
         401, "no valid token: a Hops solve carries it in its 'token' input", 2),
        ("Hops nested 100 k deep, token input first", lambda: plain.post(solve, content=deep_hops),
         422, "the JSON nests too deeply for the parser (documents may nest at most 64", 2),
        ("Hops nested 100 deep", lambda: plain.post(solve, content=_nested_after(
            _hops("/hops/latest_revision", token, **latest), 100)),
         422, "the JSON nests deeper than 64 levels", 2),
        ("Hops input data nested 100 k deep", lambda: plain.post(solve, json=deep_data),
         422, "an input's data nests too deeply for the parser (at most 64 levels)", 2),
        ("Hops upload_survey source 'bogus'", lambda: plain.post(solve, json=_hops(
            "/hops/upload_survey", token, site=("Text", [SITE]),
            points=("Point", [(1.0, 1.0, 1.0)]), source=("Text", ["bogus"]))),
         422, "input 'source' is 'bogus', not one of drone, excavator, manual", 2),
        ("Hops design 2**63", lambda: plain.post(solve, json=_hops(
            "/hops/latest_revision", token, site=("Text", [SITE]), design=("Integer", [2**63]))),
         422, f"input 'design' is {2**63:,}, outside 0 .. {MAX_ID:,}", 2),
        ("Hops survey 2**70", lambda: plain.post(solve, json=_hops(
            "/hops/embankment", token, site=("Text", [SITE]), points=("Point", [(1.0, 1.0, 0.0)]),
            survey=("Integer", [2**70]))),
         422, f"input 'survey' is {2**70:,}, outside 0 .. {MAX_ID:,}", 2),
        ("Hops step 2**70", lambda: plain.post("/hops/latest_revision", json=_hops(
            "/hops/latest_revision", token, step=("Integer", [2**70]), **latest)),
         422, f"input 'step' is {2**70:,}, outside 0 .. 2,147,483,647", 2),
        ("Hops 30 MB text/plain, no token", lambda: raw(port, "POST /solve HTTP/1.1\r\n"
            "Content-Type: text/plain\r\nContent-Length: 30000000\r\n"),
         413, f"exceeds the limit of {HOPS_MAX:,} bytes for a Hops solve (hops_max_bytes)", 1),
        ("Hops 4 MB, no token in its first 64 KiB", lambda: raw(port, "POST /solve HTTP/1.1\r\n"
            "Content-Length: 4000000\r\n", untokened_4mb),
         401, f"within the first {WINDOW:,} bytes of the body (hops_token_window_bytes", 1),
        ("16 at once: Hops 4 MB, no token", lambda: _at_once(16, lambda: raw(
            port, "POST /solve HTTP/1.1\r\nContent-Length: 4000000\r\n", untokened_4mb)),
         401, "no valid token", 3),
        ("Hops, unknown Authorization token", lambda: raw(port, "POST /hops/embankment HTTP/1.1"
            "\r\nAuthorization: Bearer emb_nobody\r\nContent-Length: 4000000\r\n"),
         401, "the token is unknown or revoked", 1),
        ("/v1/sites 3 MB, no Content-Type, no token", lambda: raw(port, "POST /v1/sites HTTP/1.1"
            "\r\nContent-Length: 3000000\r\n", b"{" * 1024),
         401, "no Authorization header", 1),
        ("16 at once: /v1/sites 3 MB, no token", lambda: _at_once(16, lambda: raw(
            port, "POST /v1/sites HTTP/1.1\r\nContent-Length: 3000000\r\n", b"{" * 1024)),
         401, "no Authorization header", 3),
        ("/v1/sites 100 MB, no Content-Type", lambda: raw(port, "POST /v1/sites HTTP/1.1\r\n"
            f"Authorization: Bearer {token}\r\nContent-Length: 100000000\r\n"),
         413, "exceeds the limit of 4,194,304 bytes for a JSON document (max_json_bytes)", 1),
        ("survey upload 50 MB, unknown token", lambda: raw(port, f"POST /v1/sites/{SITE}/surveys"
            "?format=npy HTTP/1.1\r\nAuthorization: Bearer emb_nobody\r\n"
            "Content-Length: 50000000\r\n"),
         401, "the token is unknown or revoked", 1),
        ("chunked survey upload, no token", lambda: raw(port, f"POST /v1/sites/{SITE}/surveys"
            "?format=npy HTTP/1.1\r\nTransfer-Encoding: chunked\r\n", b"400\r\n" + b"0" * 1024),
         401, "no Authorization header", 1),
        ("multipart of 1 M empty parts (60 MB)", lambda: admin.post(
            f"/v1/sites/{SITE}/surveys", content=parts, headers={"Content-Type": multipart}),
         413, "the multipart upload has more than 16 parts (max_multipart_parts)", 8),
        ("multipart part with 1 MB of headers", lambda: admin.post(
            f"/v1/sites/{SITE}/surveys", content=header, headers={"Content-Type": multipart_header}),
         422, "the multipart body cannot be read: Maximum header size exceeded", 3),
        ("site description nested 100 k deep", lambda: admin.post("/v1/sites", content=(
            b'{"name": "deep", "description": ' + b"[" * 100_000 + b"]" * 100_000 + b"}"),
            headers={"Content-Type": "application/json"}),
         422, "the JSON nests too deeply for the parser", 2),
        ("map JSON survey nested 100 k deep", lambda: admin.post(f"/v1/sites/{SITE}/surveys",
            content=b'{"frame": ' + b"[" * 100_000 + b"]" * 100_000 + b"}",
            headers={"Content-Type": "application/json"}),
         422, "the map JSON nests too deeply for the parser (documents may nest at most 64", 2),
    ]  # fmt: skip


def _stored(admin: httpx.Client) -> tuple:
    """What a refused request must not change: the sites, the site's surveys and designs,
    the tokens."""
    return (
        [s["name"] for s in admin.get("/v1/sites").json()],
        admin.get(f"/v1/sites/{SITE}/surveys").json(),
        admin.get(f"/v1/sites/{SITE}/designs").json(),
        [t["id"] for t in admin.get("/v1/tokens").json()],
    )


def test_hostile_bodies_get_4xx_before_work(served):
    figures = []
    with client_of(served) as admin, httpx.Client(base_url=served.url, timeout=60) as plain:
        assert make_site(admin, SITE)["name"] == SITE
        stored = _stored(admin)
        cases = _cases(served, plain, admin)
        assert plain.get("/healthz").status_code == 200
        poller = HealthPoller(served.url)
        poller.start()
        assert wait_until(lambda: poller.answers >= 1, deadline_s=10)  # polling as cases run
        for name, send, status, phrase, limit_s in cases:
            served.reset_peak()
            rss_before = served.rss_mib()
            start = time.monotonic()
            r = send()
            elapsed = time.monotonic() - start
            growth = served.peak_mib() - rss_before
            figures.append((name, r.status_code, elapsed, growth))
            assert r.status_code == status, (name, r.text[:300], served.errors())
            assert r.headers["content-type"] == "application/problem+json", name
            assert phrase in r.json()["detail"], (name, r.json()["detail"])
            assert elapsed < limit_s, (name, elapsed)
            assert growth < MAX_RSS_GROWTH_MIB, (name, growth)
        poller.stop_event.set()
        poller.join(5)
        assert _stored(admin) == stored
    print(f"\n[{served.backend}] case, status, time s, peak RSS over before MiB")
    for name, status, seconds, growth in figures:
        print(f"{name:48s} {status:4d} {seconds:7.2f} {growth:+8.0f}")
    print(f"/healthz slowest {poller.slowest_s:.3f} s over {poller.answers} answers")
    assert poller.failures == [] and poller.answers >= 2
    assert poller.slowest_s < MAX_HEALTH_S


# In process: the routing of the limits, no real process needed.


def _routes(routes) -> list[APIRoute]:
    """Every APIRoute of an app's routes, inside included routers too."""
    found = []
    for route in routes:
        inner = getattr(route, "original_router", None)
        if inner is not None:
            found += _routes(inner.routes)
        elif isinstance(route, APIRoute):
            found.append(route)
    return found


def _body_routes(server) -> list[APIRoute]:
    return [r for r in _routes(server.app.router.routes) if r.body_field is not None]


def test_every_route_with_a_json_body_parses_it_off_the_loop(server):
    body_routes = _body_routes(server)
    assert len(body_routes) >= 6  # tokens, sites, designs, preview, machines, poses
    assert [r.path for r in body_routes if not isinstance(r, BodyRoute)] == []


@pytest.mark.parametrize("depth", [64, 65, 900])
def test_json_deeper_than_64_levels_is_refused_on_every_body_route(server, admin, depth):
    document = b'{"x": ' + b"[" * (depth - 1) + b"]" * (depth - 1) + b"}"
    for route in _body_routes(server):
        path = route.path_format.format(
            site="nosuch", design_id=1, name="m", token_id=1, survey_id=1
        )
        method = sorted(route.methods)[0]
        r = admin.request(
            method, path, content=document, headers={"Content-Type": "application/json"}
        )
        parsed = not r.json()["type"].endswith("/json-too-deep")  # refused by the parser
        assert parsed == (depth <= 64), (method, path, r.text[:200])
        if not parsed:
            assert r.status_code == 422 and "nests" in r.json()["detail"]


def test_body_limits_go_by_route_whatever_the_media_type():
    settings = Settings(max_upload_bytes=5000, max_json_bytes=2000, hops_max_bytes=3000)
    limits = {
        ("POST", "/v1/sites/a/surveys"): 5000,
        ("POST", "/v1/sites/a/surveys/"): 5000,
        ("GET", "/v1/sites/a/surveys"): 2000,
        ("POST", "/v1/sites/a/surveys/3/map"): 2000,
        ("POST", "/v1/sites"): 2000,
        ("PATCH", "/v1/sites/a/designs/1"): 2000,
        ("POST", "/nowhere"): 2000,
        ("POST", "/solve"): 3000,
        ("POST", "/hops/embankment"): 3000,
    }
    assert {key: body_limit(settings, *key).max_bytes for key in limits} == limits
    capped = Settings(max_upload_bytes=1500, max_json_bytes=2000, hops_max_bytes=3000)
    assert body_limit(capped, "POST", "/solve").max_bytes == 1500
    assert body_limit(capped, "POST", "/v1/sites").what == " for any body (max_upload_bytes)"


@pytest.mark.parametrize(
    ("head", "phrase"),
    [
        ("POST /v1/sites HTTP/1.1\r\n", "no Authorization header"),
        ("POST /v1/tokens HTTP/1.1\r\nAuthorization: Bearer emb_x\r\n", "unknown or revoked"),
        ("POST /v1/sites/s/surveys HTTP/1.1\r\nAuthorization: Basic x\r\n", "must be 'Bearer"),
        ("PATCH /v1/sites/s/designs/1 HTTP/1.1\r\n", "no Authorization header"),
        ("POST /hops/embankment HTTP/1.1\r\nAuthorization: Bearer emb_x\r\n", "unknown"),
    ],
)
def test_a_body_without_a_valid_token_is_refused_before_it_is_read(server, head, phrase):
    """Not a byte of the declared body is sent: the 401 cannot have waited for it."""
    url = httpx.URL(server.url)
    r = raw(url.port, head + "Content-Length: 1000000\r\n", timeout_s=5)
    assert r.status_code == 401 and r.headers["content-type"] == "application/problem+json"
    assert phrase in r.json()["detail"]
    assert r.headers["www-authenticate"] == 'Bearer realm="embank"'


def test_a_hops_token_is_taken_only_from_the_bodys_window(server):
    inputs = {"site": ("Text", ["nosuch"]), "design": ("Integer", [1])}
    first = _hops("/hops/latest_revision", server.admin_token, **inputs)
    late = {"pointer": "/hops/latest_revision", "pad": "x" * 2 * WINDOW, "values": first["values"]}
    with server.client() as plain:
        ok = plain.post("/solve", json=first)
        refused = plain.post("/solve", json=late)
    assert ok.status_code == 200 and ok.json()["errors"] == [
        "Not found: site 'nosuch' does not exist"
    ]
    assert refused.status_code == 401
    assert "within the first 65,536 bytes" in refused.json()["detail"]


@pytest.mark.parametrize(("design", "refused"), [(MAX_ID, False), (MAX_ID + 1, True), (-1, True)])
def test_hops_ids_are_bounded_by_the_databases(server, design, refused):
    body = _hops(
        "/hops/latest_revision",
        server.admin_token,
        site=("Text", ["nosuch"]),
        design=("Integer", [design]),
    )
    with server.client() as plain:
        r = plain.post("/solve", json=body)
    if refused:
        assert r.status_code == 422 and r.headers["content-type"] == "application/problem+json"
        assert r.json()["detail"] == f"input 'design' is {design:,}, outside 0 .. {MAX_ID:,}"
    else:
        assert r.status_code == 200 and r.json()["errors"] == [
            "Not found: site 'nosuch' does not exist"
        ]


@pytest.mark.parametrize(("parts", "status"), [(16, 201), (17, 413)])
def test_a_multipart_upload_holds_at_most_16_parts(server, admin, site_name, parts, status):
    make_site(admin, site_name)
    boundary = "c" * 12
    field = f'--{boundary}\r\nContent-Disposition: form-data; name="f"\r\n\r\nv\r\n'
    z = np.arange(20, dtype=np.float32).reshape(4, 5)
    body = (
        (
            field * (parts - 1)
            + f'--{boundary}\r\nContent-Disposition: form-data; name="file"; filename="m.npy"\r\n\r\n'
        ).encode()
        + npy_bytes(z)
        + f"\r\n--{boundary}--\r\n".encode()
    )
    r = admin.post(
        f"/v1/sites/{site_name}/surveys",
        content=body,
        headers={"Content-Type": f"multipart/form-data; boundary={boundary}"},
    )
    assert r.status_code == status, r.text
    if status == 413:
        assert r.json()["detail"] == (
            "the multipart upload has more than 16 parts (max_multipart_parts)"
        )
        assert admin.get(f"/v1/sites/{site_name}/surveys").json() == []
