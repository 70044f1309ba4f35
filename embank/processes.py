"""Child processes of `embank` subcommands: start them, wait until they serve, stop them.

``embank demo`` starts the relay, the service and the worker with these; the client, browser
and demo tests start their services with them too. Each child runs in its own process group
with its output in a log file, so a Ctrl-C reaches only the parent, which stops the children.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class Child:
    """A process this program started: its name, the Popen handle and its log file."""

    name: str
    proc: subprocess.Popen
    log_path: Path

    def log_tail(self, lines: int = 20) -> str:
        try:
            return "\n".join(self.log_path.read_text(errors="replace").splitlines()[-lines:])
        except OSError:
            return ""


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def embank_argv(*args: str) -> list[str]:
    """argv that runs an `embank` subcommand with this interpreter."""
    return [sys.executable, "-m", "embank", *args]


def spawn(name: str, argv: list[str], *, log_dir: Path, env: dict[str, str] | None = None) -> Child:
    """Start argv in its own process group, stdout and stderr to log_dir/<name>.log."""
    log_path = Path(log_dir) / f"{name}.log"
    with open(log_path, "wb") as log:
        proc = subprocess.Popen(
            argv,
            stdout=log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env={**os.environ, **(env or {})},
            start_new_session=True,  # a Ctrl-C reaches only us; we stop the children ourselves
        )
    return Child(name, proc, log_path)


def check_alive(child: Child | None) -> None:
    """RuntimeError with the tail of its log when the child has exited."""
    if child is not None and child.proc.poll() is not None:
        raise RuntimeError(
            f"{child.name} exited with code {child.proc.returncode}:\n{child.log_tail()}"
        )


def wait_http_ready(url: str, *, timeout_s: float, child: Child | None = None) -> None:
    """Poll url until it answers 200; RuntimeError naming the child when it dies or time runs out."""
    import httpx

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        check_alive(child)
        with contextlib.suppress(httpx.HTTPError):
            if httpx.get(url, timeout=2.0).status_code == 200:
                return
        time.sleep(0.2)
    tail = "" if child is None else f"\n{child.log_tail()}"
    raise RuntimeError(f"{url} was not ready within {timeout_s:.0f} s{tail}")


def wait_tcp_ready(port: int, *, timeout_s: float, child: Child | None = None) -> None:
    """Wait until something accepts TCP connections on 127.0.0.1:port."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        check_alive(child)
        with (
            contextlib.suppress(OSError),
            socket.create_connection(("127.0.0.1", port), timeout=1.0),
        ):
            return
        time.sleep(0.2)
    raise RuntimeError(f"nothing listened on 127.0.0.1:{port} within {timeout_s:.0f} s")


def stop(child: Child, *, timeout_s: float = 10.0) -> int | None:
    """SIGTERM the child's process group (twice: uvicorn waits for open streams after the
    first), SIGKILL after timeout_s; its exit code."""
    proc = child.proc
    for sig, wait_s in ((signal.SIGTERM, 1.5), (signal.SIGTERM, timeout_s), (signal.SIGKILL, 5.0)):
        if proc.poll() is not None:
            break
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, sig)
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(timeout=wait_s)
    return proc.poll()


def stop_all(children: list[Child]) -> None:
    """Stop children in reverse start order."""
    for child in reversed(children):
        stop(child)


def start_service(
    db_url: str,
    *,
    log_dir: Path,
    port: int | None = None,
    secure: bool = False,
    extra: tuple[str, ...] = (),
) -> tuple[Child, str]:
    """`embank serve` on a free port (--insecure-dev unless secure), ready on /readyz: (child, URL)."""
    port = port or free_port()
    argv = embank_argv("serve", "--db", db_url, "--host", "127.0.0.1", "--port", str(port), *extra)
    if not secure:
        argv.append("--insecure-dev")
    child = spawn("service", argv, log_dir=log_dir)
    url = f"http://127.0.0.1:{port}"
    try:
        wait_http_ready(url + "/readyz", timeout_s=60, child=child)
    except BaseException:
        stop(child)
        raise
    return child, url


def start_secured_service(db_url: str, *, log_dir: Path) -> tuple[Child, str, str]:
    """`embank serve` that needs tokens, with a fresh admin token: (child, URL, token)."""
    argv = embank_argv("token", "create", "--role", "admin", "--site", "*", "--db", db_url)
    done = subprocess.run(argv, check=True, capture_output=True, text=True, timeout=120)
    child, url = start_service(db_url, log_dir=log_dir, secure=True)
    return child, url, done.stdout.strip()
