"""A local rosbridge v2 protocol server (JSON over WebSocket) for development, CI and demos.

No rosbridge_server can be installed on these machines, so this relay stands in for it; a
real site runs rosbridge_server next to ROS on the machine and points the service and the
worker at it instead. The relay implements the subset the project and roslibpy use, with
rosbridge's semantics (details in bridge/relay_state.py and docs/bridge.md):

* ``advertise`` / ``unadvertise`` / ``publish`` (a publish without advertise advertises
  implicitly; ``latch`` keeps the last message for late subscribers until the topic's last
  publisher leaves);
* ``subscribe`` / ``unsubscribe`` with ``throttle_rate`` [ms] and ``queue_length``;
* ``advertise_service`` / ``unadvertise_service`` / ``call_service`` / ``service_response``
  (a failed call answers ``result: false``), and a few ``/rosapi/*`` services;
* ``status`` messages for malformed JSON, unknown ops and bad fields; ``set_level``.

Not implemented: fragments, png/cbor compression, actions, authentication. Frames up to
``max_frame_bytes`` (16 MiB by default; real rosbridge drops frames over 10 MiB). Each
client has its own send queue and task: a malformed message or a dying client never
disturbs the others.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import threading
from typing import TYPE_CHECKING

from embank.bridge.relay_state import DEFAULT_MAX_FRAME_BYTES, Client, RelayState

if TYPE_CHECKING:
    from websockets.asyncio.server import ServerConnection

LOGGER = logging.getLogger("embank.bridge.relay")


async def _sender(client: Client) -> None:
    """Send one client's queued frames in order until its connection closes."""
    from websockets.exceptions import ConnectionClosed

    try:
        while True:
            await client.wake.wait()
            client.wake.clear()
            while client.outbox:
                await client.connection.send(client.outbox.popleft())
    except ConnectionClosed:
        pass


async def _serve_client(state: RelayState, connection: ServerConnection) -> None:
    from websockets.exceptions import ConnectionClosed

    client = state.add_client(connection)
    LOGGER.info("client %d connected from %s", client.number, connection.remote_address)
    sender = asyncio.get_running_loop().create_task(_sender(client))
    try:
        async for frame in connection:
            if isinstance(frame, bytes):
                state.status(client, "error", "binary frames (CBOR, BSON) are not supported")
                continue
            state.handle_text(client, frame)
    except ConnectionClosed:
        pass
    except Exception:  # a bug must not take the relay or other clients down
        LOGGER.exception("client %d: unexpected error; closing its connection", client.number)
    finally:
        state.remove_client(client)
        sender.cancel()
        LOGGER.info("client %d disconnected", client.number)


async def serve(
    *,
    host: str = "127.0.0.1",
    port: int = 9090,
    max_frame_bytes: int = DEFAULT_MAX_FRAME_BYTES,
    ready: asyncio.Future[int] | None = None,
    stop: asyncio.Event | None = None,
) -> None:
    """Run the relay until ``stop`` is set (forever when None); ``ready`` gets the bound port."""
    from websockets.asyncio.server import serve as ws_serve

    if max_frame_bytes < 1024:
        raise ValueError(f"max_frame_bytes must be >= 1024, got {max_frame_bytes!r}")
    state = RelayState()

    async def handler(connection: ServerConnection) -> None:
        await _serve_client(state, connection)

    async with ws_serve(
        handler,
        host,
        port,
        max_size=max_frame_bytes,
        compression=None,
        max_queue=64,
        write_limit=4 * max_frame_bytes,
    ) as server:
        bound = server.sockets[0].getsockname()[1]
        LOGGER.info("rosbridge relay listening on ws://%s:%d", host, bound)
        if ready is not None:
            ready.set_result(bound)
        await (stop.wait() if stop is not None else asyncio.Future())


class RelayThread:
    """The relay on its own event loop in a daemon thread: for tests, the demo, benchmarks.

    ``port=0`` picks a free port; read it from ``port`` after ``start()``. ``stop()`` closes
    every connection (clients see the server go away, as when rosbridge is killed).
    """

    def __init__(
        self,
        *,
        host: str = "127.0.0.1",
        port: int = 0,
        max_frame_bytes: int = DEFAULT_MAX_FRAME_BYTES,
    ):
        self.host = host
        self.port = port
        self.max_frame_bytes = max_frame_bytes
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def start(self, timeout_s: float = 10.0) -> RelayThread:
        started = threading.Event()
        failure: list[BaseException] = []

        def run() -> None:
            loop = self._loop = asyncio.new_event_loop()
            self._stop = asyncio.Event()
            ready: asyncio.Future[int] = loop.create_future()

            def on_ready(bound: asyncio.Future[int]) -> None:
                self.port = bound.result()
                started.set()

            ready.add_done_callback(on_ready)
            task = loop.create_task(
                serve(
                    host=self.host,
                    port=self.port,
                    max_frame_bytes=self.max_frame_bytes,
                    ready=ready,
                    stop=self._stop,
                )
            )
            try:
                loop.run_until_complete(task)
            except BaseException as exc:  # noqa: BLE001 - reported to start()
                failure.append(exc)
                started.set()
            finally:
                loop.close()

        self._thread = threading.Thread(target=run, name="rosbridge-relay", daemon=True)
        self._thread.start()
        if not started.wait(timeout_s) or failure:
            raise RuntimeError(f"the relay did not start on {self.host}:{self.port}: {failure}")
        return self

    def stop(self, timeout_s: float = 10.0) -> None:
        if self._loop is None or self._stop is None or self._thread is None:
            return
        with contextlib.suppress(RuntimeError):
            self._loop.call_soon_threadsafe(self._stop.set)
        self._thread.join(timeout_s)
        self._thread = None
        self._loop = None

    def __enter__(self) -> RelayThread:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
