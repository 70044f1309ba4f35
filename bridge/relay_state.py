"""State and semantics of the local rosbridge relay: topics, subscriptions, services.

See bridge/relay.py for what is implemented; this module holds no sockets, only the
bookkeeping that the server in bridge/relay.py drives from its event loop.
"""

from __future__ import annotations

import asyncio
import collections
import itertools
import json
import logging
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

from embank.bridge.errors import RelayRequestError
from embank.bridge.jsonspan import JsonSpanError, parse_object_keeping

LOGGER = logging.getLogger("embank.bridge.relay")
DEFAULT_MAX_FRAME_BYTES = 16 * 1024 * 1024  # real rosbridge drops frames over 10 MiB
CLIENT_QUEUE_LIMIT = 512  # frames waiting for one slow client before the oldest is dropped
STATUS_LEVELS = {"none": 0, "error": 1, "warning": 2, "info": 3}
_KEEP_RAW = frozenset({"msg"})


ROSOUT_TOPIC = "/rosout_agg"
ROSOUT_LEVELS = {"error": 8, "warning": 4, "info": 2}  # rosgraph_msgs/Log levels


def ros1_type(type_: str) -> str:
    """``pkg/msg/Type`` (ROS 2 spelling) as ``pkg/Type``: both name one message type."""
    parts = type_.split("/")
    return f"{parts[0]}/{parts[2]}" if len(parts) == 3 and parts[1] == "msg" else type_


@dataclass
class Subscription:
    """One client's merged subscriptions to one topic."""

    requests: dict[str, tuple[int, int]] = field(default_factory=dict)  # id -> (throttle, queue)
    last_sent_s: float = float("-inf")
    pending: collections.deque = field(default_factory=collections.deque)
    flusher: asyncio.Task | None = None

    @property
    def throttle_s(self) -> float:
        return min(t for t, _ in self.requests.values()) / 1000.0

    @property
    def queue_length(self) -> int:
        return max(q for _, q in self.requests.values())


class Connection(Protocol):
    """What the relay needs of a client's WebSocket (websockets' ServerConnection)."""

    async def send(self, message: str) -> None: ...


@dataclass
class Client:
    """A connected WebSocket client and what it advertised and subscribed."""

    number: int
    connection: Connection
    outbox: collections.deque[str] = field(default_factory=collections.deque)
    wake: asyncio.Event = field(default_factory=asyncio.Event)
    subscriptions: dict[str, Subscription] = field(default_factory=dict)
    published: dict[str, bool] = field(default_factory=dict)  # topic -> latch
    services: set[str] = field(default_factory=set)
    # rosbridge_server 0.11 sends no status ops (it logs); a client asks with set_level
    status_level: int = STATUS_LEVELS["none"]

    def send(self, text: str) -> None:
        if len(self.outbox) >= CLIENT_QUEUE_LIMIT:
            self.outbox.popleft()
            LOGGER.warning("client %d is slow: dropped its oldest queued frame", self.number)
        self.outbox.append(text)
        self.wake.set()


@dataclass
class Topic:
    type: str | None = None
    latched: str | None = None
    publishers: set[int] = field(default_factory=set)


def _field(msg: Mapping[str, Any], name: str) -> str:
    """The non-empty string field ``name`` of a request; RelayRequestError naming it else."""
    value = msg.get(name)
    if not isinstance(value, str) or not value:
        raise RelayRequestError(f"{msg.get('op')}: field {name!r} must be a str, got {value!r}")
    return value


class RelayState:
    """Topics, services and clients of one relay; every method runs on the relay's loop."""

    def __init__(self) -> None:
        self.topics: dict[str, Topic] = {}
        self.clients: dict[int, Client] = {}
        self.services: dict[str, tuple[int, str]] = {}  # name -> (client number, type)
        # relay id -> (caller's client number, caller's call id, provider's client number)
        self.pending_calls: dict[str, tuple[int, object, int]] = {}
        self._ids = itertools.count(1)

    # --- dispatch -----------------------------------------------------------------------
    def handle_text(self, client: Client, text: str) -> None:
        try:
            msg, raw = parse_object_keeping(text, _KEEP_RAW)
        except JsonSpanError as exc:  # rosbridge_server drops such a frame without a log line
            self.status(client, "error", f"malformed JSON: {exc}", rosout=False)
            return
        op = msg.get("op")
        handler = getattr(self, f"op_{op}", None) if isinstance(op, str) else None
        if handler is None:
            self.status(client, "error", f"unknown operation {op!r}", msg.get("id"))
            return
        try:
            handler(client, msg, raw)
        except RelayRequestError as exc:
            self.status(client, "error", str(exc), msg.get("id"))
        except (TypeError, ValueError, KeyError, AttributeError) as exc:  # a field of a wrong type
            self.status(client, "error", f"{op}: invalid field: {exc}", msg.get("id"))

    def status(
        self,
        client: Client,
        level: str,
        text: str,
        msg_id: object = None,
        *,
        rosout: bool = True,
    ) -> None:
        """Tell the client (a status op, if its set_level asks) and log it on /rosout_agg."""
        LOGGER.info("client %d: %s: %s", client.number, level, text)
        if rosout:
            self._log_rosout(client, level, text, msg_id)
        if STATUS_LEVELS[level] <= client.status_level:
            out: dict[str, object] = {"op": "status", "level": level, "msg": text}
            if msg_id is not None:
                out["id"] = msg_id
            client.send(json.dumps(out))

    def _log_rosout(self, client: Client, level: str, text: str, msg_id: object) -> None:
        """A rosgraph_msgs/Log on /rosout_agg worded as rosbridge_server's own log lines."""
        if ROSOUT_TOPIC not in self.topics or level not in ROSOUT_LEVELS:
            return
        where = f"[Client {client.number}]" + ("" if msg_id is None else f" [id: {msg_id}]")
        secs, nsecs = divmod(time.time_ns(), 1_000_000_000)
        log = {
            "header": {"seq": 0, "stamp": {"secs": secs, "nsecs": nsecs}, "frame_id": ""},
            "level": ROSOUT_LEVELS[level],
            "name": "/rosbridge_relay",
            "msg": f"{where} {text}",
            "file": "relay_state.py",
            "function": "RelayState.status",
            "line": 0,
            "topics": [],
        }
        text_out = (
            '{"op": "publish", "topic": "' + ROSOUT_TOPIC + '", "msg": ' + json.dumps(log) + "}"
        )
        for other in list(self.clients.values()):
            sub = other.subscriptions.get(ROSOUT_TOPIC)
            if sub is not None:
                self._deliver(other, sub, text_out)

    # --- topics -------------------------------------------------------------------------
    def _topic(self, name: str, type_: str | None) -> Topic:
        topic = self.topics.setdefault(name, Topic())
        if type_ and topic.type and ros1_type(type_) != ros1_type(topic.type):
            raise RelayRequestError(f"topic {name} already has type {topic.type}, not {type_}")
        if type_:
            topic.type = type_
        return topic

    def op_advertise(self, client: Client, msg: dict, raw: dict) -> None:
        name = _field(msg, "topic")
        topic = self._topic(name, _field(msg, "type"))
        topic.publishers.add(client.number)
        client.published[name] = bool(msg.get("latch", False))

    def op_unadvertise(self, client: Client, msg: dict, raw: dict) -> None:
        name = _field(msg, "topic")
        if client.published.pop(name, None) is None:
            raise RelayRequestError(f"unadvertise: topic {name} is not advertised by this client")
        self._drop_publisher(name, client.number)

    def _drop_publisher(self, name: str, number: int) -> None:
        topic = self.topics.get(name)
        if topic is not None:
            topic.publishers.discard(number)
            if not topic.publishers:
                topic.latched = None

    def op_publish(self, client: Client, msg: dict, raw: dict) -> None:
        name = _field(msg, "topic")
        if not isinstance(msg.get("msg"), dict):
            raise RelayRequestError(f"publish to {name}: field 'msg' must be an object")
        topic = self._topic(name, None)
        latch = bool(msg.get("latch", False)) or client.published.get(name, False)
        if name not in client.published:
            client.published[name] = latch
            topic.publishers.add(client.number)
        text = '{"op": "publish", "topic": ' + json.dumps(name) + ', "msg": ' + raw["msg"] + "}"
        if latch:
            topic.latched = text
        for other in list(self.clients.values()):
            sub = other.subscriptions.get(name)
            if sub is not None:
                self._deliver(other, sub, text)

    def op_subscribe(self, client: Client, msg: dict, raw: dict) -> None:
        name = _field(msg, "topic")
        topic = self._topic(name, msg.get("type") or None)
        throttle_ms = int(msg.get("throttle_rate", 0) or 0)
        queue_length = int(msg.get("queue_length", 0) or 0)
        if throttle_ms < 0 or queue_length < 0:
            raise RelayRequestError(
                f"subscribe to {name}: throttle_rate and queue_length must be >= 0"
            )
        if msg.get("compression") not in (None, "none"):
            self.status(
                client,
                "warning",
                f"compression {msg['compression']!r} is not supported; sending JSON",
            )
        sub_id = str(msg.get("id") or f"subscribe:{name}")
        sub = client.subscriptions.get(name)
        if sub is None:
            sub = client.subscriptions[name] = Subscription()
        is_new_request = sub_id not in sub.requests
        sub.requests[sub_id] = (throttle_ms, queue_length)
        # Every new subscriber gets the latched message, a second one of the same client too
        # (its callback was not registered when the first replay went out).
        if is_new_request and topic.latched is not None:
            sub.last_sent_s = float("-inf")
            self._deliver(client, sub, topic.latched)

    def op_unsubscribe(self, client: Client, msg: dict, raw: dict) -> None:
        name = _field(msg, "topic")
        sub = client.subscriptions.get(name)
        if sub is None:
            return
        sub_id = msg.get("id")
        if sub_id is not None and str(sub_id) in sub.requests and len(sub.requests) > 1:
            del sub.requests[str(sub_id)]
            return
        self._cancel(client.subscriptions.pop(name))

    @staticmethod
    def _cancel(sub: Subscription) -> None:
        if sub.flusher is not None:
            sub.flusher.cancel()

    def _deliver(self, client: Client, sub: Subscription, text: str) -> None:
        now = time.monotonic()
        if sub.queue_length == 0:
            if now - sub.last_sent_s >= sub.throttle_s:
                sub.last_sent_s = now
                client.send(text)
            return
        if sub.pending.maxlen != sub.queue_length:
            sub.pending = collections.deque(sub.pending, maxlen=sub.queue_length)
        sub.pending.append(text)
        if sub.flusher is None or sub.flusher.done():
            sub.flusher = asyncio.get_running_loop().create_task(self._flush(client, sub))

    @staticmethod
    async def _flush(client: Client, sub: Subscription) -> None:
        while sub.pending:
            wait_s = sub.last_sent_s + sub.throttle_s - time.monotonic()
            if wait_s > 0:
                await asyncio.sleep(wait_s)
            if not sub.pending:
                break
            sub.last_sent_s = time.monotonic()
            client.send(sub.pending.popleft())

    # --- services -----------------------------------------------------------------------
    def op_advertise_service(self, client: Client, msg: dict, raw: dict) -> None:
        name = _field(msg, "service")
        previous = self.services.get(name)
        if previous is not None and previous[0] != client.number:
            self.status(
                client, "warning", f"service {name} was provided by another client; replaced"
            )
        self.services[name] = (client.number, str(msg.get("type") or ""))
        client.services.add(name)

    def op_unadvertise_service(self, client: Client, msg: dict, raw: dict) -> None:
        name = _field(msg, "service")
        if self.services.get(name, (None,))[0] == client.number:
            del self.services[name]
        client.services.discard(name)

    def op_call_service(self, client: Client, msg: dict, raw: dict) -> None:
        name = _field(msg, "service")
        call_id = msg.get("id")
        builtin = getattr(self, "rosapi_" + name.removeprefix("/rosapi/"), None)
        if name.startswith("/rosapi/") and builtin is not None:
            self._respond(client, name, call_id, builtin(msg.get("args") or {}), True)
            return
        offered = self.services.get(name)
        provider = None if offered is None else self.clients.get(offered[0])
        if provider is None:
            text = f"Service {name} does not exist"
            self._log_rosout(client, "error", f"call_service: {text}", call_id)
            self._respond(client, name, call_id, text, False)
            return
        relay_id = f"relay:{next(self._ids)}"
        self.pending_calls[relay_id] = (client.number, call_id, provider.number)
        request = {
            "op": "call_service",
            "service": name,
            "args": msg.get("args") or {},
            "id": relay_id,
        }
        provider.send(json.dumps(request))

    def op_service_response(self, client: Client, msg: dict, raw: dict) -> None:
        relay_id = str(msg.get("id"))
        pending = self.pending_calls.pop(relay_id, None)
        if pending is None:
            raise RelayRequestError(f"service_response: no call is waiting for id {relay_id!r}")
        caller = self.clients.get(pending[0])
        if caller is not None:
            values = msg.get("values", {})
            self._respond(
                caller,
                str(msg.get("service")),
                pending[1],
                values,
                msg.get("result", True) is not False,
            )

    @staticmethod
    def _respond(
        client: Client, service: str, call_id: object, values: object, result: bool
    ) -> None:
        out = {"op": "service_response", "service": service, "values": values, "result": result}
        if call_id is not None:
            out["id"] = call_id
        client.send(json.dumps(out))

    def rosapi_topics(self, args: Mapping[str, Any]) -> dict[str, Any]:
        names = sorted(self.topics)
        return {"topics": names, "types": [self.topics[n].type or "" for n in names]}

    def rosapi_topic_type(self, args: Mapping[str, Any]) -> dict[str, Any]:
        topic = self.topics.get(str(args.get("topic")))
        return {"type": (topic.type or "") if topic else ""}

    def rosapi_services(self, args: Mapping[str, Any]) -> dict[str, Any]:
        return {"services": sorted(self.services)}

    def rosapi_get_time(self, args: Mapping[str, Any]) -> dict[str, Any]:
        secs, nsecs = divmod(time.time_ns(), 1_000_000_000)
        return {"time": {"secs": secs, "nsecs": nsecs}}

    def op_set_level(self, client: Client, msg: dict, raw: dict) -> None:
        level = msg.get("level")
        if level not in STATUS_LEVELS:
            raise RelayRequestError(
                f"set_level: level must be one of {list(STATUS_LEVELS)}, got {level!r}"
            )
        client.status_level = STATUS_LEVELS[level]

    # --- clients ------------------------------------------------------------------------
    def add_client(self, connection: Connection) -> Client:
        client = Client(number=next(self._ids), connection=connection)
        self.clients[client.number] = client
        return client

    def remove_client(self, client: Client) -> None:
        self.clients.pop(client.number, None)
        for sub in client.subscriptions.values():
            self._cancel(sub)
        for name in client.published:
            self._drop_publisher(name, client.number)
        for name in client.services:
            if self.services.get(name, (None,))[0] == client.number:
                del self.services[name]
        for relay_id, (caller_no, call_id, provider_no) in list(self.pending_calls.items()):
            if provider_no == client.number:
                del self.pending_calls[relay_id]
                caller = self.clients.get(caller_no)
                if caller is not None:
                    self._respond(caller, "", call_id, "the service provider disconnected", False)
            elif caller_no == client.number:
                del self.pending_calls[relay_id]
