"""Connections a client holds open against a real `embank serve` (service.http.connections):
heads that never finish (slow-loris) are answered 408 and closed within the header timeout
while /healthz answers, and when they fill the connection cap the longest waiting gives its
place to a new connection; a head over its size limit gets 431, a connection past a cap of
busy connections gets a 503 problem+json with Retry-After, and keep-alive connections end
after their idle time and their last allowed request. Before, nothing timed out a partial head: 1,100 of them took every
file descriptor and failed every route."""

from __future__ import annotations

import contextlib
import json
import selectors
import socket
import time

import httpx
import pytest
from hostile_server import HealthPoller, serve_hostile
from svc_helpers import FRAME

from embank.service.http.connections import EVICT_AFTER_S
from tests.support.polling import wait_until

HEADER_TIMEOUT_S = 3.0
MAX_CONNECTIONS = 330
KEEP_ALIVE_S = 1.0
MAX_REQUESTS = 3
MAX_HEAD_BYTES = 16 * 1024
SLOW_LORIS = 300
SLACK_S = 2.0  # scheduling on a loaded machine
SITE = "conn-site"


@pytest.fixture(scope="module", params=["sqlite"])
def served(request, tmp_path_factory):
    """One server for the module: connections are the same on either database."""
    env = {
        "EMBANK_HEADER_TIMEOUT_S": str(HEADER_TIMEOUT_S),
        "EMBANK_MAX_CONNECTIONS": str(MAX_CONNECTIONS),
        "EMBANK_KEEP_ALIVE_TIMEOUT_S": str(KEEP_ALIVE_S),
        "EMBANK_KEEP_ALIVE_MAX_REQUESTS": str(MAX_REQUESTS),
        "EMBANK_MAX_REQUEST_HEAD_BYTES": str(MAX_HEAD_BYTES),
    }
    yield from serve_hostile(request, tmp_path_factory.mktemp("connections"), env)


def _connect(served) -> socket.socket:
    return socket.create_connection(("127.0.0.1", served.port), timeout=10)


def _read_all(sock: socket.socket) -> bytes:
    data = b""
    with contextlib.suppress(ConnectionResetError):
        while chunk := sock.recv(65536):
            data += chunk
    return data


def _status_and_body(data: bytes) -> tuple[int, dict[str, str], dict]:
    head, _, body = data.partition(b"\r\n\r\n")
    lines = head.decode("latin-1").split("\r\n")
    headers = dict(line.lower().split(": ", 1) for line in lines[1:])
    return int(lines[0].split()[1]), headers, json.loads(body)


def _until_closed(socks: list[socket.socket], deadline_s: float, drip: list[socket.socket]):
    """{socket: (seconds until the server closed it, bytes it sent)}; the drip sockets get
    one more header byte every 0.2 s meanwhile (a head that keeps coming, never ending)."""
    start = time.monotonic()
    received = {s: b"" for s in socks}
    closed: dict[socket.socket, tuple[float, bytes]] = {}
    with selectors.DefaultSelector() as sel:
        for s in socks:
            s.setblocking(False)
            sel.register(s, selectors.EVENT_READ)
        next_drip = start
        while len(closed) < len(socks) and time.monotonic() - start < deadline_s:
            if time.monotonic() >= next_drip:
                next_drip += 0.2
                for s in drip:
                    if s not in closed:
                        with contextlib.suppress(OSError):
                            s.send(b"a")
            for key, _ in sel.select(timeout=0.05):
                s = key.fileobj
                try:
                    chunk = s.recv(65536)
                except ConnectionResetError:
                    chunk = b""
                if chunk:
                    received[s] += chunk
                    continue
                closed[s] = (time.monotonic() - start, received[s])
                sel.unregister(s)
    return closed


def test_slow_loris_heads_get_408_within_the_header_timeout_while_healthz_answers(served):
    poller = HealthPoller(served.url)
    poller.start()
    try:
        socks = [_connect(served) for _ in range(SLOW_LORIS)]
        for s in socks:
            s.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\nX-Slow: ")
        answers_before = poller.answers
        with httpx.Client(base_url=served.url, timeout=5) as c:
            healthz = c.get("/healthz")  # while all of them are held
        closed = _until_closed(socks, HEADER_TIMEOUT_S + SLACK_S + 5, drip=socks[:10])
    finally:
        poller.stop_event.set()
        poller.join(5)
        for s in socks:
            s.close()
    assert healthz.status_code == 200
    assert len(closed) == SLOW_LORIS, f"{SLOW_LORIS - len(closed)} partial heads still open"
    slowest_s = max(seconds for seconds, _ in closed.values())
    assert slowest_s <= HEADER_TIMEOUT_S + SLACK_S, slowest_s
    status, headers, problem = _status_and_body(next(iter(closed.values()))[1])
    assert (status, headers["connection"]) == (408, "close")
    assert headers["content-type"] == "application/problem+json"
    assert problem["detail"] == (
        f"the request's head did not arrive within {HEADER_TIMEOUT_S:g} s (header_timeout_s)"
    )
    assert {_status_and_body(data)[0] for _, data in closed.values()} == {408}
    assert poller.failures == [] and poller.answers > answers_before, poller.failures


def test_unfinished_heads_filling_the_cap_give_their_place_to_a_whole_request(served):
    """The whole request is retried until the server, by its own clock (its accept times,
    which lag the client's connects on a loaded machine), has held socks[0] EVICT_AFTER_S:
    until then it is refused 503, then it evicts socks[0] (408) and answers 200."""
    socks = []
    refusals: list[bytes] = []

    def whole_request_answered() -> bool:
        with _connect(served) as whole:
            whole.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n")
            answer = _read_all(whole)
        if answer.startswith(b"HTTP/1.1 200 OK"):
            return True
        refusals.append(answer)
        return False

    try:
        for _ in range(MAX_CONNECTIONS):
            s = _connect(served)
            s.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\nX-Slow: ")
            socks.append(s)
        answered = wait_until(whole_request_answered, deadline_s=HEADER_TIMEOUT_S + SLACK_S)
        socks[0].settimeout(5)
        status, _, problem = _status_and_body(_read_all(socks[0]))  # the longest waiting
    finally:
        for s in socks:
            s.close()
    assert answered, refusals[-1][:200]
    assert {_status_and_body(r)[0] for r in refusals} <= {503}, refusals
    assert status == 408
    assert problem["detail"].startswith("no whole request head came in "), (
        "the heads timed out before the eviction: the test proves nothing",
        problem["detail"],
    )
    waited_s = float(problem["detail"].removeprefix("no whole request head came in ").split()[0])
    assert EVICT_AFTER_S <= waited_s <= HEADER_TIMEOUT_S, waited_s
    assert problem["detail"].endswith(
        f"s while the service held its limit of {MAX_CONNECTIONS} open connections "
        "(max_connections)"
    )


def test_a_head_over_its_size_limit_gets_431(served):
    with _connect(served) as s:
        s.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\n")
        with contextlib.suppress(BrokenPipeError, ConnectionResetError):
            for _ in range(2 * MAX_HEAD_BYTES // 1024):
                s.sendall(b"X-Pad: " + b"a" * 1015 + b"\r\n")
        status, headers, problem = _status_and_body(_read_all(s))
    assert (status, headers["connection"]) == (431, "close")
    assert problem["detail"] == (
        f"the request's head is larger than the limit of {MAX_HEAD_BYTES} bytes "
        "(max_request_head_bytes)"
    )


def test_a_connection_past_the_cap_gets_503_with_retry_after_and_healthz_recovers(served):
    with httpx.Client(
        base_url=served.url, headers={"Authorization": f"Bearer {served.token}"}
    ) as c:
        r = c.post("/v1/sites", json={"name": SITE, "frame": FRAME})
        assert r.status_code in (201, 409), r.text
    streams = []
    try:
        for _ in range(MAX_CONNECTIONS):  # SSE streams: connections that stay open by design
            s = _connect(served)
            s.sendall(
                f"GET /v1/sites/{SITE}/events HTTP/1.1\r\nHost: x\r\n"
                f"Authorization: Bearer {served.token}\r\n\r\n".encode()
            )
            streams.append(s)
        for s in streams:
            assert s.recv(65536).startswith(b"HTTP/1.1 200 OK")
        with _connect(served) as extra:
            extra.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n")
            status, headers, problem = _status_and_body(_read_all(extra))
    finally:
        for s in streams:
            s.close()
    assert (status, headers["retry-after"], headers["connection"]) == (503, "1", "close")
    assert headers["content-type"] == "application/problem+json"
    assert problem["detail"] == (
        f"the service holds its limit of {MAX_CONNECTIONS} open connections (max_connections); "
        "retry later"
    )

    def healthy() -> bool:
        with httpx.Client(base_url=served.url, timeout=5) as c:
            return c.get("/healthz").status_code == 200

    assert wait_until(healthy, deadline_s=10, poll_s=0.2)  # the streams' sockets are freed


def test_a_kept_alive_connection_closes_after_its_last_request_and_when_idle(served):
    with _connect(served) as s:
        replies = []
        for _ in range(MAX_REQUESTS):
            s.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n")
            replies.append(_one_response(s))
        assert s.recv(65536) == b""  # closed after the last allowed request
    assert [status for status, _ in replies] == [200] * MAX_REQUESTS
    assert [h.get("connection") for _, h in replies] == [None] * (MAX_REQUESTS - 1) + ["close"]
    with _connect(served) as idle:
        idle.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n")
        assert _one_response(idle)[0] == 200
        start = time.monotonic()
        assert idle.recv(65536) == b""
        idle_s = time.monotonic() - start
    assert KEEP_ALIVE_S - 0.2 <= idle_s <= KEEP_ALIVE_S + SLACK_S, idle_s


def _one_response(s: socket.socket) -> tuple[int, dict[str, str]]:
    """The status and headers of one Content-Length response read from s."""
    data = b""
    while b"\r\n\r\n" not in data:
        data += s.recv(65536)
    head, _, body = data.partition(b"\r\n\r\n")
    lines = head.decode("latin-1").split("\r\n")
    headers = dict(line.lower().split(": ", 1) for line in lines[1:])
    while len(body) < int(headers["content-length"]):
        body += s.recv(65536)
    return int(lines[0].split()[1]), headers
