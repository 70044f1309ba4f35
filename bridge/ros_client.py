"""One rosbridge connection through roslibpy: reconnect with backoff, maps under the tile scheme.

roslibpy's Twisted transport reconnects by itself (ReconnectingClientFactory: exponential
backoff from ``initial_delay_s`` up to ``max_delay_s``) and re-sends every topic's
subscribe/advertise about 1 s after a reconnect. On top of that this wrapper

* publishes only while connected (``publish`` returns False otherwise), so nothing stale is
  queued inside roslibpy to flood out after a reconnect: owners re-publish their latest
  state from ``on_connect`` instead;
* splits and reassembles maps under bridge/tiles.py, so no message exceeds the limit;
* runs subscriber callbacks on one dispatcher thread, never on the Twisted reactor thread,
  so a slow callback (storing a survey) never stalls the connection;
* reads what rosbridge says about our ops: ``status`` ops (the protocol's answer, which
  roslibpy drops) and, because rosbridge_server 0.11 (ROS 1) only logs its refusals, the
  error lines its node writes to ``/rosout_agg`` (``[id: advertise:/topic:7] ...``). A
  refusal whose op id names one of this client's topics goes to ``on_refusal`` callbacks.

The Twisted reactor runs in a daemon thread and can start only once per process; every
RosClient of a process shares it.
"""

from __future__ import annotations

import logging
import queue
import re
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from embank.bridge.checks import MachineLimits, check_manifest, check_manifest_bytes
from embank.bridge.errors import InputRefused
from embank.bridge.gridmap import DEFAULT_FRAME_ID, GRIDMAP_TYPE
from embank.bridge.tiles import (
    DEFAULT_MAX_MESSAGE_BYTES,
    ReceivedMap,
    TileAssembler,
    manifest_from_msg,
    manifest_msg,
    manifest_topic,
    map_messages,
    publish_frame,
    tile_topic,
)
from embank.terrain.elevation_map import ElevationMap

LOGGER = logging.getLogger("embank.bridge.ros_client")
STRING_TYPE = {1: "std_msgs/String", 2: "std_msgs/msg/String"}
# Where a rosbridge node's log lines go, their type and the lowest level that is an error
# (rosgraph_msgs/Log ERROR = 8; rcl_interfaces/msg/Log ERROR = 40). Both are subscribed: the
# server's ROS version need not be the one of our messages, and it ignores the other one.
ROSOUT = (("/rosout_agg", "rosgraph_msgs/Log", 8), ("/rosout", "rcl_interfaces/msg/Log", 40))
LOG_TOPICS = frozenset(topic for topic, _, _ in ROSOUT)
PROBE_OP = "embank_log_probe"
PROBE_TRIES, PROBE_INTERVAL_S = 10, 0.3
_LOG_ID = re.compile(r"\[id: ([^\]]+)\]\s*(.*)", re.S)
# what reading a message of the wrong shape raises (a data list of objects: TypeError)
MALFORMED = (ValueError, TypeError, KeyError, AttributeError)


@dataclass(frozen=True)
class Refusal:
    """rosbridge refused one of our ops: which, on what topic, in rosbridge's own words."""

    op: str
    topic: str
    message: str
    at_s: float  # time.monotonic() when it arrived


@dataclass(frozen=True)
class ClientStatus:
    """The connection as its owner reports it: up or not, and how often it came and went."""

    connected: bool
    url: str
    last_error: str | None
    connects: int
    disconnects: int
    refusals: int


def refusal_of(op_id: object, message: str, topics: Mapping[str, set[str]]) -> Refusal | None:
    """A Refusal when op_id (roslibpy's ``op:topic:n``) is an op we do on one of topics.

    ``topics`` maps each topic to the ops this client sends on it (a subscriber does not
    take another client's refused publish on the same topic for its own).
    """
    parts = str(op_id).split(":")
    if len(parts) < 3 or parts[0] not in topics.get(parts[1], ()):
        return None
    return Refusal(parts[0], parts[1], message, time.monotonic())


class RosClient:
    """A rosbridge client that survives rosbridge restarts.

    Parameters
    ----------
    url : rosbridge WebSocket URL, e.g. ``ws://127.0.0.1:9090``.
    ros_version : 1 or 2, the message layout and type names to use.
    initial_delay_s, max_delay_s : reconnect backoff bounds in [s].
    """

    def __init__(
        self,
        url: str,
        *,
        ros_version: int = 1,
        initial_delay_s: float = 0.5,
        max_delay_s: float = 5.0,
    ) -> None:
        if not url.startswith(("ws://", "wss://")):
            raise ValueError(f"url must start with ws:// or wss://, got {url!r}")
        if ros_version not in (1, 2):
            raise ValueError(f"ros_version must be 1 or 2, got {ros_version!r}")
        if not 0 < initial_delay_s <= max_delay_s:
            raise ValueError(
                f"need 0 < initial_delay_s <= max_delay_s, got {initial_delay_s}, {max_delay_s}"
            )
        self.url = url
        self.ros_version = ros_version
        self._delays = (initial_delay_s, max_delay_s)
        self._ros: Any = None  # the roslibpy.Ros once started (roslibpy has no types)
        self._topics: dict[tuple[str, str, bool], Any] = {}  # (name, type, latch) -> Topic
        self._lock = threading.Lock()
        self._connect_callbacks: list[Callable[[], None]] = []
        self._disconnect_callbacks: list[Callable[[], None]] = []
        # (callback, args) for the dispatcher thread; None stops it
        self._calls: queue.Queue[tuple[Callable[..., None], tuple[Any, ...]] | None] = queue.Queue()
        self._dispatcher: threading.Thread | None = None
        self._stopped = threading.Event()
        self.connects = 0
        self.disconnects = 0
        self.last_error: str | None = None
        self._last_stamp_ns = 0
        self._own_topics: dict[str, set[str]] = {}  # topic -> the ops we send on it
        self._refusal_callbacks: list[Callable[[Refusal], None]] = []
        self.refusals = 0
        self.last_refusal: Refusal | None = None
        self.log_live = threading.Event()  # our log channel has carried a line back

    # --- lifecycle ----------------------------------------------------------------------
    def start(self) -> RosClient:
        """Start connecting in the background; returns at once (see wait_connected)."""
        import roslibpy

        self._dispatcher = threading.Thread(target=self._dispatch, name="ros-dispatch", daemon=True)
        self._dispatcher.start()
        ros = roslibpy.Ros(self.url)
        factory = ros.factory
        factory.initialDelay, factory.maxDelay = self._delays
        factory.delay = self._delays[0]
        original_failed = factory.clientConnectionFailed

        def connection_failed(connector: Any, reason: Any) -> None:  # Twisted's
            self.last_error = f"connection failed: {reason.getErrorMessage()}"
            original_failed(connector, reason)

        factory.clientConnectionFailed = connection_failed
        ros.on("ready", self._on_ready)
        ros.on("close", self._on_close)
        self._ros = ros
        factory.manager.run()
        for rosout, log_type, error_level in ROSOUT:
            self.subscribe(rosout, log_type, self._log_reader(error_level), on_dispatcher=False)
        return self

    def _log_reader(self, error_level: int) -> Callable[[dict[str, Any]], None]:
        """A subscriber of one log topic whose lines from error_level up are errors."""
        return lambda msg: self._on_log(msg, error_level)

    def wait_connected(self, timeout_s: float = 10.0) -> bool:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if self.connected:
                return True
            time.sleep(0.02)
        return self.connected

    @property
    def connected(self) -> bool:
        return bool(self._ros is not None and self._ros.is_connected)

    def stop(self) -> None:
        """Close the connection for good (no reconnect) and stop the dispatcher."""
        from twisted.internet import reactor

        self._stopped.set()
        self._calls.put(None)
        ros, self._ros = self._ros, None
        if ros is None:
            return
        reactor.callFromThread(ros.factory.stopTrying)
        if ros.is_connected:
            try:
                ros.close(timeout=5)
            except Exception as exc:  # noqa: BLE001 - closing a dead link is not an error
                LOGGER.debug("closing %s: %s", self.url, exc)
            # roslibpy returns once the close is queued; wait for the closing handshake so
            # what was published last is on the wire before a process exits.
            end = time.monotonic() + 3.0
            while ros.is_connected and time.monotonic() < end:
                time.sleep(0.02)

    def on_connect(self, callback: Callable[[], None]) -> None:
        """Call callback (on the dispatcher thread) after every (re)connection."""
        self._connect_callbacks.append(callback)

    def on_disconnect(self, callback: Callable[[], None]) -> None:
        self._disconnect_callbacks.append(callback)

    def on_refusal(self, callback: Callable[[Refusal], None]) -> None:
        """Call callback(refusal) (on the dispatcher thread) when rosbridge refuses our op."""
        self._refusal_callbacks.append(callback)

    def _refused(self, op_id: object, message: str) -> None:
        refusal = refusal_of(op_id, message, self._own_topics)
        if refusal is None:
            return
        self.refusals += 1
        self.last_refusal = refusal
        LOGGER.warning("rosbridge refused %s on %s: %s", refusal.op, refusal.topic, message)
        for callback in self._refusal_callbacks:
            self._calls.put((callback, (refusal,)))

    def _on_status_op(self, message: Mapping[str, Any]) -> None:
        if str(message.get("level", "error")) in ("error", "err", "warning", "warn"):
            self._refused(message.get("id", ""), str(message.get("msg", "")))

    def _on_log(self, msg: Mapping[str, Any], error_level: int) -> None:
        match = _LOG_ID.search(str(msg.get("msg", "")))
        if match and match.group(1).startswith(f"{PROBE_OP}:"):
            self.log_live.set()
        elif match and int(msg.get("level", 0) or 0) >= error_level:
            self._refused(match.group(1), match.group(2).strip())

    def _probe_log(self, connection: int) -> None:
        """Send an op rosbridge refuses until its log line comes back on /rosout_agg.

        rosbridge's own subscriber to the log needs a moment to connect after our subscribe;
        a refusal logged before that is lost. Owners wait for ``log_live`` (bounded) before
        publishing, so a refused publish is seen. A server that logs nowhere we read never
        answers; the probe stops after PROBE_TRIES.
        """
        for k in range(PROBE_TRIES):
            ros = self._ros
            if self.log_live.is_set() or self.connects != connection or not self.connected:
                return
            ros.send_on_ready({"op": PROBE_OP, "id": f"{PROBE_OP}:{k}"})
            self.log_live.wait(PROBE_INTERVAL_S)

    def _on_ready(self, proto: Any) -> None:
        # roslibpy registers no handler for "status" ops and drops them: read them here
        proto._message_handlers["status"] = self._on_status_op
        self.connects += 1
        self.last_error = None
        self.log_live.clear()
        threading.Thread(
            target=self._probe_log, args=(self.connects,), name="ros-log-probe", daemon=True
        ).start()
        for callback in self._connect_callbacks:
            self._calls.put((callback, ()))

    def _on_close(self, _proto: Any) -> None:
        self.disconnects += 1
        if not self._stopped.is_set():
            self.last_error = "connection lost"
        for callback in self._disconnect_callbacks:
            self._calls.put((callback, ()))

    def _dispatch(self) -> None:
        while True:
            item = self._calls.get()
            if item is None:
                return
            callback, args = item
            try:
                callback(*args)
            except Exception:  # a failing callback must not stop later ones
                LOGGER.exception("callback %r failed", callback)

    def status(self) -> ClientStatus:
        return ClientStatus(
            connected=self.connected,
            url=self.url,
            last_error=self.last_error,
            connects=self.connects,
            disconnects=self.disconnects,
            refusals=self.refusals,
        )

    # --- plain topics -------------------------------------------------------------------
    def _topic(self, name: str, type_: str, *, latch: bool = False) -> Any:
        """The publishing Topic of (name, type, latch), advertised once."""
        import roslibpy

        key = (name, type_, latch)
        self._own_topics.setdefault(name, set()).update(("advertise", "publish", "unadvertise"))
        with self._lock:
            topic = self._topics.get(key)
            if topic is None:
                topic = self._topics[key] = roslibpy.Topic(self._ros, name, type_, latch=latch)
        return topic

    def publish(
        self, name: str, type_: str, msg: Mapping[str, Any], *, latch: bool = False
    ) -> bool:
        """Publish when connected; False (nothing queued) when rosbridge is away."""
        if not self.connected:
            return False
        self._topic(name, type_, latch=latch).publish(dict(msg))
        return True

    def subscribe(
        self,
        name: str,
        type_: str,
        callback: Callable[[dict[str, Any]], None],
        *,
        throttle_ms: int = 0,
        queue_length: int = 0,
        on_dispatcher: bool = True,
    ) -> None:
        """Subscribe; roslibpy re-subscribes after reconnects. Callbacks run on the dispatcher."""

        def deliver(message: Mapping[str, Any]) -> None:
            if on_dispatcher:
                self._calls.put((callback, (dict(message),)))
            else:
                callback(dict(message))

        import roslibpy

        if name not in LOG_TOPICS:
            self._own_topics.setdefault(name, set()).update(("subscribe", "unsubscribe"))
        # A fresh Topic per subscription: roslibpy ignores a second subscribe on one Topic.
        roslibpy.Topic(
            self._ros, name, type_, throttle_rate=throttle_ms, queue_length=queue_length
        ).subscribe(deliver)

    # --- maps ---------------------------------------------------------------------------
    def next_stamp_ns(self) -> int:
        """A strictly increasing stamp: receivers keep only maps newer than the last one."""
        with self._lock:
            self._last_stamp_ns = max(time.time_ns(), self._last_stamp_ns + 1)
            return self._last_stamp_ns

    def publish_map(
        self,
        topic: str,
        layers: Mapping[str, ElevationMap],
        *,
        revision: int | None = None,
        stamp_ns: int | None = None,
        max_message_bytes: int = DEFAULT_MAX_MESSAGE_BYTES,
        decimals: int | None = None,
        latch: bool = True,
        frame_id: str = DEFAULT_FRAME_ID,
    ) -> bool:
        """Publish a map (whole or as tiles, bridge/tiles.py); False when not connected."""
        if not self.connected:
            return False
        stamp_ns = self.next_stamp_ns() if stamp_ns is None else stamp_ns
        msgs = map_messages(
            layers,
            stamp_ns=stamp_ns,
            revision=revision,
            ros_version=self.ros_version,
            max_message_bytes=max_message_bytes,
            decimals=decimals,
            topic=topic,
            frame_id=frame_id,
        )
        # The manifest goes first (a whole map then finds its revision), the tiles after it
        # (a new subscriber to a tile topic gets the latched tile).
        string_type = STRING_TYPE[self.ros_version]
        self._topic(manifest_topic(topic), string_type, latch=latch).publish(
            manifest_msg(msgs.manifest)
        )
        gridmap_type = GRIDMAP_TYPE[self.ros_version]
        for k, text in enumerate(msgs.tile_texts):
            self._publish_text(tile_topic(topic, k), gridmap_type, text, latch=latch)
        if msgs.whole_text is not None:
            self._publish_text(topic, gridmap_type, msgs.whole_text, latch=latch)
        return self.connected

    def _publish_text(self, name: str, type_: str, text: str, *, latch: bool) -> None:
        """Publish a message already encoded (bridge/tiles.py measured exactly these bytes).

        roslibpy's Topic still advertises (and re-advertises after a reconnect); only the
        publish frame is built here, the JSON roslibpy would send, NaN literals included.
        """
        topic = self._topic(name, type_, latch=latch)
        topic.advertise()
        frame = publish_frame(name, text, id_=f"publish:{name}:{self._ros.id_counter}", latch=latch)
        payload = frame.encode("utf-8")
        self._ros.factory.on_ready(lambda proto: proto.send_message(payload))

    def subscribe_map(
        self,
        topic: str,
        callback: Callable[[ReceivedMap], None],
        *,
        throttle_ms: int = 0,
        queue_length: int = 1,
        crs: str | None = None,
        expect_manifest: bool = False,
        limits: Callable[[], MachineLimits] | None = None,
        on_refused: Callable[[InputRefused], None] | None = None,
    ) -> None:
        """Receive whole or tiled maps on topic; callback gets each newer complete map.

        ``expect_manifest``: a whole map waits for its manifest (and so has its revision);
        leave it False for plain GridMap publishers, which send none. ``limits``: what a
        machine may send (bridge/checks.py), checked on every message before it is decoded
        and before a manifest's tile topics are subscribed; ``on_refused`` gets (on the
        dispatcher) every message dropped, as an InputRefused naming why.
        """
        assembler = TileAssembler(crs=crs, expect_manifest=expect_manifest, limits=limits)
        lock = threading.Lock()
        tile_topics: set[int] = set()
        gridmap_type = GRIDMAP_TYPE[self.ros_version]

        def listen(name: str, type_: str, callback: Callable[[dict[str, Any]], None]) -> None:
            self.subscribe(
                name,
                type_,
                callback,
                throttle_ms=throttle_ms,
                queue_length=queue_length,
                on_dispatcher=False,
            )

        def refused(exc: Exception, reason: str) -> None:
            LOGGER.warning("dropped a map message on %s: %s", topic, exc)
            if on_refused is not None:
                why = exc if isinstance(exc, InputRefused) else InputRefused(reason, str(exc))
                self._calls.put((on_refused, (why,)))

        def handle(add: Callable[..., ReceivedMap | None], reason: str, *args: Any) -> None:
            try:
                with lock:
                    received = add(*args)
            except MALFORMED as exc:
                refused(exc, reason)
                return
            if received is not None:
                self._calls.put((callback, (received,)))

        def tile_handler(k: int) -> Callable[[dict[str, Any]], None]:
            return lambda m: handle(assembler.add_tile, "tile", k, m)

        def on_manifest(msg: dict[str, Any]) -> None:
            try:
                if limits is not None:
                    check_manifest_bytes(msg, limits(), what="a tile manifest")
                manifest = manifest_from_msg(msg)
                if limits is not None:
                    check_manifest(manifest, limits(), what="a tile manifest")
            except MALFORMED as exc:
                refused(exc, "manifest")
                return
            for k in range(len(manifest["tiles"])):
                if k not in tile_topics:
                    tile_topics.add(k)
                    listen(tile_topic(topic, k), gridmap_type, tile_handler(k))
            handle(assembler.add_manifest, "manifest", manifest)

        listen(manifest_topic(topic), STRING_TYPE[self.ros_version], on_manifest)
        listen(topic, gridmap_type, lambda m: handle(assembler.add_whole, "layout", m))
