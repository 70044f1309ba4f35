"""A real `embank serve` under RLIMIT_AS for the hostile tests: its process, its memory
figures (VmRSS, VmHWM reset through /proc/<pid>/clear_refs), an admin token, a /healthz
poller and a raw-socket request. A module makes its fixture with ``serve_hostile``."""

from __future__ import annotations

import contextlib
import json
import os
import resource
import socket
import subprocess
import sys
import threading
from pathlib import Path

import httpx
from svc_helpers import child_pids, free_socket, wait_served

# Measured 2026-12-16 in 100 MB steps: 800 MB passes on both databases, at 700 MB the
# normal flows' LandXML export (108,000 cells) runs out of memory.
HOSTILE_AS_BYTES = int(os.environ.get("EMBANK_HOSTILE_AS_BYTES", 800_000_000))
MAX_POINTS = 1_000_000
BODY_TIMEOUT_S = 2.0


def hostile_env(tmp: Path) -> dict:
    env = dict(os.environ)
    env.update(
        {
            "EMBANK_MAX_POINTS": str(MAX_POINTS),
            "EMBANK_MAX_UPLOAD_BYTES": str(64 * 1024 * 1024),
            "EMBANK_BODY_READ_TIMEOUT_S": str(BODY_TIMEOUT_S),
            "EMBANK_DECODE_TIMEOUT_S": "20",
            "EMBANK_EXPORT_MAX_CELLS": json.dumps({"viewer": 50_000, "designer": 1_000_000}),
            "EMBANK_EXPORT_CACHE_DIR": str(tmp / "exports"),
            "EMBANK_POLL_INTERVAL_S": "0.05",
            "EMBANK_TOKEN_CACHE_S": "0",
            "EMBANK_LOG_LEVEL": "WARNING",
            "MALLOC_ARENA_MAX": "2",  # glibc reserves 64 MB of address space per arena
        }
    )
    return env


def limit_memory() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (HOSTILE_AS_BYTES, HOSTILE_AS_BYTES))


class Served:
    def __init__(self, db_url: str, tmp: Path, env: dict | None = None):
        sock = free_socket()
        self.port = sock.getsockname()[1]
        sock.close()
        self.log = open(tmp / "serve.log", "wb")  # noqa: SIM115
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "embank", "serve", "--db", db_url, "--port", str(self.port)],
            env={**hostile_env(tmp), **(env or {})},
            stdout=self.log,
            stderr=subprocess.STDOUT,
            preexec_fn=limit_memory,
        )
        self.log_path = tmp / "serve.log"
        self.url = f"http://127.0.0.1:{self.port}"
        wait_served(self.proc, self.url, log_path=self.log_path)

    def errors(self) -> list[str]:
        """The last lines of the service log naming an error (shown when an assertion fails)."""
        text = self.log_path.read_text(errors="replace").replace("\\n", "\n")
        return [line for line in text.splitlines() if "Error" in line][-5:]

    def rss_mib(self) -> float:
        return status_kib(self.proc.pid, "VmRSS") / 1024

    def reset_peak(self) -> None:
        for pid in (self.proc.pid, *self.workers()):
            with contextlib.suppress(OSError):  # a worker killed meanwhile
                Path(f"/proc/{pid}/clear_refs").write_text("5")

    def workers(self) -> list[int]:
        """The service's child processes: its decode workers (service.ingest.decodes)."""
        return child_pids(self.proc.pid)

    def worker_peak_mib(self) -> float:
        peaks = []
        for pid in self.workers():
            with contextlib.suppress(OSError):
                peaks.append(status_kib(pid, "VmHWM") / 1024)
        return max(peaks, default=0.0)

    def peak_mib(self) -> float:
        return status_kib(self.proc.pid, "VmHWM") / 1024

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10)
        self.log.close()


def status_kib(pid: int, field: str) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1])
    raise AssertionError(f"no {field} in /proc/{pid}/status")


def admin_token(db_url: str) -> str:
    from embank.service.auth import create_token
    from embank.service.storage.db import Database

    db = Database(db_url)
    db.migrate()
    _, secret = create_token(db, role="admin", sites=["*"])
    db.dispose()
    return secret


# the poller's process: GET /healthz every 0.2 s until its stdin closes, a line per answer
POLL_SCRIPT = """
import http.client, sys, threading, time
from urllib.parse import urlsplit
where = urlsplit(sys.argv[1])
done = threading.Event()
threading.Thread(target=lambda: (sys.stdin.read(), done.set()), daemon=True).start()
while not done.wait(0.2):
    start = time.monotonic()
    try:
        conn = http.client.HTTPConnection(where.hostname, where.port, timeout=10)
        conn.request("GET", "/healthz")
        status = conn.getresponse().status
        conn.close()
        line = f"{'ok' if status == 200 else 'status'} {time.monotonic() - start} {status}"
    except Exception as exc:
        line = f"fail {time.monotonic() - start} {exc!r}"
    print(line, flush=True)
"""


class HealthPoller(threading.Thread):
    """GET /healthz every 0.2 s from a process of its own, as an outside client sees it (the
    test's own process, busy sending a hostile body, would time its own GIL too); keeps the
    slowest answer and any failure."""

    def __init__(self, url: str):
        super().__init__(daemon=True)
        self.url, self.stop_event = url, threading.Event()
        self.slowest_s, self.failures, self.answers = 0.0, [], 0

    def run(self) -> None:
        proc = subprocess.Popen(
            [sys.executable, "-I", "-c", POLL_SCRIPT, self.url],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        assert proc.stdin is not None and proc.stdout is not None
        stdin = proc.stdin
        threading.Thread(
            target=lambda: (self.stop_event.wait(), stdin.close()), daemon=True
        ).start()
        for line in proc.stdout:
            kind, seconds, said = line.rstrip("\n").split(" ", 2)
            self.slowest_s = max(self.slowest_s, float(seconds))
            if kind == "ok":
                self.answers += 1
            else:
                self.failures.append(said if kind == "fail" else f"status {said}")
        proc.wait(timeout=10)


def serve_hostile(request, tmp_path, env: dict | None = None):
    """Yield a Served on the database of request.param ("sqlite" or "postgres"); env adds
    settings."""
    db_url = (
        f"sqlite:///{tmp_path / 'hostile.db'}"
        if request.param == "sqlite"
        else request.getfixturevalue("own_pg_url")  # no other test's server claims its jobs
    )
    token = admin_token(db_url)
    running = Served(db_url, tmp_path, env)
    running.token = token
    running.backend = request.param
    yield running
    running.stop()


def client_of(served, token=None) -> httpx.Client:
    return httpx.Client(
        base_url=served.url,
        headers={"Authorization": f"Bearer {token or served.token}"},
        timeout=60,
    )


def raw_request(c: httpx.Client, head: str) -> httpx.Response:
    """Send a request head (no body) on a socket of its own; the parsed reply."""
    url = httpx.URL(str(c.base_url))
    auth = c.headers["Authorization"]
    with socket.create_connection((url.host, url.port), timeout=10) as s:
        s.sendall(f"{head}Host: x\r\nAuthorization: {auth}\r\n\r\n".encode())
        data = b""
        while chunk := s.recv(65536):
            data += chunk
    head_bytes, _, body = data.partition(b"\r\n\r\n")
    lines = head_bytes.decode("latin-1").split("\r\n")
    headers = [tuple(h.split(": ", 1)) for h in lines[1:]]
    return httpx.Response(int(lines[0].split()[1]), headers=headers, content=body)
