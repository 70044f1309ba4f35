"""Run the app under uvicorn so that a SIGTERM stops it promptly and cleanly (exit code 0).

uvicorn stops in this order: stop accepting, wait for open connections to finish (up to
``timeout_graceful_shutdown``, then cancel them), lifespan shutdown. An SSE stream never
finishes by itself, so the lifespan shutdown is too late to end it. ``StreamClosingServer``
tells the event hub at the start of the shutdown instead: SSE streams end (a complete
chunked response) and long-polls answer at once, then uvicorn closes their connections;
the decode workers are killed then too, so an upload being decoded answers 503 at once.
``timeout_graceful_shutdown`` stays as the backstop for any other slow request.

A server that owns its process (``serve``) also freezes the objects alive once it has started
(service.http.collector), so the collector's full passes do not walk them while it serves,
and guards its connections (service.http.connections: head deadline and size, connection
cap, requests per keep-alive connection; uvicorn's keep-alive timeout from the settings).
"""

from __future__ import annotations

import contextlib
import logging
import os
import resource
import signal
import socket
import sys
import threading
from collections.abc import Callable
from types import FrameType
from typing import NoReturn

import uvicorn
from fastapi import FastAPI

from embank.service.http.collector import freeze_long_lived_objects
from embank.service.http.connections import OVERFLOW_SHARE, ConnectionLimits, guarded_protocol
from embank.service.settings import Settings

log = logging.getLogger("embank.service.http.serving")

GRACEFUL_SHUTDOWN_S = 5  # whole seconds, as uvicorn takes them
# Stack reserved per thread started after serve() begins (request threads, job worker, event
# hub): glibc's default is RLIMIT_STACK, 8 MB, which under a memory limit (RLIMIT_AS) made
# "can't start new thread" a 500 once 16 request threads were alive. 4 MB is far above what
# the code needs (JSON nesting is capped at 64 levels, schemas.maps.MAX_JSON_DEPTH).
THREAD_STACK_BYTES = 4 * 1024 * 1024
STARTUP_FAILURE = 3  # uvicorn's exit code when the server never started
# File descriptors kept for what is not a client connection: the database pool (up to 30),
# the decode workers' sockets, export files, the event listener, logs.
FD_RESERVE = 256


class StreamClosingServer(uvicorn.Server):
    """A uvicorn server that closes the app's event streams when it begins to shut down, and
    with freeze_when_started freezes the objects alive once it has started."""

    def __init__(
        self,
        config: uvicorn.Config,
        *,
        on_shutdown: Callable[[], None],
        freeze_when_started: bool = False,
    ):
        super().__init__(config)
        self._on_shutdown = on_shutdown
        self._freeze = freeze_when_started

    async def startup(self, sockets: list[socket.socket] | None = None) -> None:
        await super().startup(sockets)
        if self._freeze and not self.should_exit:
            frozen = freeze_long_lived_objects()  # also the gauge embank_gc_frozen_objects
            log.info("objects frozen", extra={"frozen_objects": frozen})

    async def shutdown(self, sockets: list[socket.socket] | None = None) -> None:
        self._on_shutdown()
        await super().shutdown(sockets)


def server_for(
    app: FastAPI, config: uvicorn.Config, *, freeze_when_started: bool = False
) -> StreamClosingServer:
    """The server of ``service.http.app.create_app``'s app under config; freeze_when_started for a
    server that owns its process (not one of a test's several apps)."""
    ctx = app.state.ctx

    def on_shutdown() -> None:
        ctx.hub.close_streams()
        ctx.decoder.close()  # a decode in progress gets a 503 now, not at the grace's end

    return StreamClosingServer(
        config, on_shutdown=on_shutdown, freeze_when_started=freeze_when_started
    )


def serve(app: FastAPI, *, host: str, port: int, grace_s: int = GRACEFUL_SHUTDOWN_S) -> int:
    """Serve app on host:port until SIGINT/SIGTERM; the exit code (0 after a graceful stop).

    uvicorn re-raises the signal it stopped on once it has restored the previous handlers;
    a do-nothing SIGTERM handler in place during the run makes that re-raise a no-op, so a
    requested stop exits 0 rather than dying of the signal (SIGINT: uvicorn.run's habit).
    The handler stays after the run: a second SIGTERM (``embank.processes.stop`` sends one
    1.5 s after the first) during the teardown must not turn a clean stop into rc -15.
    """
    settings = app.state.ctx.settings
    config = uvicorn.Config(
        app,
        host=host,
        port=port,
        log_config=None,
        access_log=False,
        lifespan="on",
        timeout_graceful_shutdown=grace_s,
        http=guarded_protocol(connection_limits(settings)),
        timeout_keep_alive=settings.keep_alive_timeout_s,  # a float works: it goes to call_later
    )
    server = server_for(app, config, freeze_when_started=True)
    threading.stack_size(THREAD_STACK_BYTES)
    signal.signal(signal.SIGTERM, _stopped_by_signal)
    with contextlib.suppress(KeyboardInterrupt):
        server.run()
    return 0 if server.started else STARTUP_FAILURE


def connection_limits(settings: Settings) -> ConnectionLimits:
    """The settings' connection limits, max_connections lowered so that the connections it
    allows (and the refused ones answered past it) fit in RLIMIT_NOFILE beside FD_RESERVE."""
    soft, _hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    cap = connection_cap(settings.max_connections, None if soft == resource.RLIM_INFINITY else soft)
    if cap < settings.max_connections:
        log.warning(
            "max_connections %d lowered to %d: RLIMIT_NOFILE is %d",
            settings.max_connections,
            cap,
            soft,
        )
    return ConnectionLimits(
        header_timeout_s=settings.header_timeout_s,
        max_head_bytes=settings.max_request_head_bytes,
        max_connections=cap,
        max_requests=settings.keep_alive_max_requests,
    )


def connection_cap(wanted: int, nofile: int | None) -> int:
    """The connection cap under a file descriptor limit of nofile (None: no limit): wanted,
    or less, so that the cap and the refused connections answered past it
    (service.http.connections.overflow_of, at most cap * (1 + OVERFLOW_SHARE) + 1) fit
    beside FD_RESERVE."""
    if nofile is None:
        return wanted
    room = nofile - FD_RESERVE
    return max(1, min(wanted, int((room - 1) / (1 + OVERFLOW_SHARE))))


def exit_now(code: int) -> NoReturn:
    """End the process after serve(): the lifespan closed the database, the workers and the
    decode processes, so the interpreter's teardown (freeing every object: seconds of wall
    time on a loaded machine) is skipped."""
    logging.shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


def _stopped_by_signal(signum: int, frame: FrameType | None) -> None:
    """The re-raised SIGTERM after uvicorn's graceful stop: nothing left to do."""
