"""One scripted rosbridge exchange against the real rosbridge_server (ROS 1) and our relay.

Three raw WebSocket clients (A publishes, B subscribes, C watches /rosout_agg, where
rosbridge_server 0.11 reports what it refuses) run the same script on both servers; the
replies each client gets after each step are compared op by op. The relay must match the
real server on every step except those in KNOWN_DIFFERENCES (also listed in docs/bridge.md),
and on those it must differ exactly as stated, so the list stays true.
"""

from __future__ import annotations

import contextlib
import json
import queue
import re
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import pytest
from websockets.sync.client import connect as ws_connect

from embank.bridge.relay import RelayThread

pytestmark = pytest.mark.xdist_group("conformance")  # one worker runs the script (--dist loadgroup)


def _op(op: str, **fields) -> str:
    return json.dumps({"op": op, **fields})


S = "std_msgs/String"
SCRIPT = [  # (step name, client, frame, seconds to wait for the replies)
    (
        "watch the log",
        "C",
        _op("subscribe", id="log", topic="/rosout_agg", type="rosgraph_msgs/Log"),
        0.5,
    ),
    ("subscribe", "B", _op("subscribe", id="s1", topic="/conf/chatter", type=S), 0.3),
    ("advertise", "A", _op("advertise", id="a1", topic="/conf/chatter", type=S), 1.5),
    ("publish", "A", _op("publish", id="p1", topic="/conf/chatter", msg={"data": "one"}), 1.0),
    (
        "advertise latched",
        "A",
        _op("advertise", id="a2", topic="/conf/latched", type=S, latch=True),
        1.0,
    ),
    (
        "publish latched",
        "A",
        _op("publish", id="p2", topic="/conf/latched", msg={"data": "kept"}, latch=True),
        0.5,
    ),
    ("late subscribe", "B", _op("subscribe", id="s2", topic="/conf/latched", type=S), 1.5),
    (
        "throttled subscribe",
        "B",
        _op("subscribe", id="s3", topic="/conf/fast", type=S, throttle_rate=2000),
        0.3,
    ),
    ("advertise fast", "A", _op("advertise", id="a3", topic="/conf/fast", type=S), 1.5),
    *[
        (
            f"burst {k}",
            "A",
            _op("publish", id=f"f{k}", topic="/conf/fast", msg={"data": f"f{k}"}),
            0.05,
        )
        for k in range(5)
    ],
    ("burst settles", "A", None, 1.0),
    (
        "call a missing service",
        "B",
        _op("call_service", id="c1", service="/conf/nope", args={}),
        1.0,
    ),
    ("unknown op", "A", _op("fly", id="x1"), 1.0),
    (
        "type clash",
        "A",
        _op("advertise", id="a4", topic="/conf/chatter", type="std_msgs/Int32"),
        1.0,
    ),
    ("malformed JSON", "A", "{not json", 0.5),
    (
        "publish without advertise",
        "A",
        _op("publish", id="p5", topic="/conf/never", msg={"data": "?"}),
        1.0,
    ),
    ("advertise for spelling", "A", _op("advertise", id="a5", topic="/conf/spell", type=S), 1.0),
    ("subscribe for spelling", "B", _op("subscribe", id="s5", topic="/conf/spell", type=S), 1.5),
    (
        "ROS 2 spelling",
        "A",
        _op("advertise", id="a6", topic="/conf/spell", type="std_msgs/msg/String"),
        1.0,
    ),
    (
        "publish after both spellings",
        "A",
        _op("publish", id="p6", topic="/conf/spell", msg={"data": "s"}),
        1.0,
    ),
    (
        "a field of the wrong type",
        "A",
        _op("publish", id="p7", topic="/conf/chatter", msg={"data": 5}),
        1.0,
    ),
]
KNOWN_DIFFERENCES = {
    # step: (real server, relay) replies as {client: [...]}
    "ROS 2 spelling": (
        {
            "C": [("refused", "a6")]
        },  # ROS 1 rosbridge: "std_msgs/msg/String is not a valid type string"
        {},  # the relay takes pkg/msg/Type and pkg/Type as one type (it stands in for ROS 2 too)
    ),
    "publish without advertise": (
        {
            "C": [("refused", "p5")]
        },  # ROS 1 rosbridge: "Cannot infer topic type ... not yet advertised"
        {},  # the relay advertises implicitly (as ROS 2's rosbridge does)
    ),
    "a field of the wrong type": (
        {"C": [("refused", "p7")]},  # rosbridge checks fields against the message definition
        {"B": [("publish", "/conf/chatter", {"data": 5})]},  # the relay has no definitions
    ),
}
_LOG_ID = re.compile(r"\[id: ([^\]]+)\]")


def _normalised(frame: str):
    """What a reply means, without wording or ids a server makes up; None to ignore it."""
    msg = json.loads(frame)
    op = msg.get("op")
    if op == "publish" and msg.get("topic") == "/rosout_agg":
        log = msg["msg"]
        match = _LOG_ID.search(log.get("msg", ""))
        return ("refused", match.group(1)) if log.get("level", 0) >= 8 and match else None
    if op == "publish":
        return ("publish", msg["topic"], msg["msg"])
    if op == "service_response":
        return (
            "service_response",
            msg.get("service"),
            msg.get("values"),
            msg.get("result"),
            msg.get("id"),
        )
    if op == "status":
        return ("status", msg.get("level"), msg.get("id"))
    return (op,)


def run_script(url: str) -> dict[str, dict[str, list]]:
    """{step: {client: [normalised replies]}} of the script against the server at url."""
    with contextlib.ExitStack() as stack:
        sockets = {name: stack.enter_context(ws_connect(url, max_size=None)) for name in "ABC"}
        return _merge_bursts(_run(sockets))


def _run(sockets: dict) -> dict[str, dict[str, list]]:
    inbox: dict[str, queue.Queue] = {name: queue.Queue() for name in sockets}

    def pump(name: str) -> None:
        try:
            for frame in sockets[name]:
                inbox[name].put(frame)
        except Exception:  # noqa: BLE001 - the socket closed at the end of the script
            return

    threads = [threading.Thread(target=pump, args=(n,), daemon=True) for n in sockets]
    for t in threads:
        t.start()
    replies: dict[str, dict[str, list]] = {}
    for step, client, frame, wait_s in SCRIPT:
        if frame is not None:
            sockets[client].send(frame)
        time.sleep(wait_s)
        got = {}
        for name, q in inbox.items():
            items = [n for n in (_normalised(q.get_nowait()) for _ in range(q.qsize())) if n]
            if items:
                got[name] = items
        replies[step] = got
    return replies


def _merge_bursts(replies: dict) -> dict:
    """The throttled burst as one step: when inside it a message arrives does not matter."""
    merged: dict[str, list] = {}
    for step in [s for s in replies if s.startswith("burst")]:
        for client, items in replies.pop(step).items():
            merged.setdefault(client, []).extend(items)
    replies["burst"] = merged
    return replies


@pytest.fixture(scope="module")
def exchanges(real_ros1):
    """(real server's replies, relay's replies): the script runs on both at once, each on
    its own sockets (its waits are the time the real server needs between steps)."""
    with RelayThread() as relay, ThreadPoolExecutor(max_workers=2) as pool:
        real = pool.submit(run_script, real_ros1.url)
        relay_replies = pool.submit(run_script, relay.url)
        return real.result(), relay_replies.result()


def test_the_script_means_what_it_says_on_the_real_server(exchanges):
    real, _ = exchanges
    assert real["publish"] == {"B": [("publish", "/conf/chatter", {"data": "one"})]}
    assert real["late subscribe"] == {"B": [("publish", "/conf/latched", {"data": "kept"})]}
    assert real["burst"] == {"B": [("publish", "/conf/fast", {"data": "f0"})]}
    assert real["call a missing service"] == {
        "B": [("service_response", "/conf/nope", "Service /conf/nope does not exist", False, "c1")],
        "C": [("refused", "c1")],
    }
    assert real["unknown op"] == {"C": [("refused", "x1")]}
    assert real["type clash"] == {"C": [("refused", "a4")]}
    assert real["malformed JSON"] == {}
    assert real["publish after both spellings"] == {
        "B": [("publish", "/conf/spell", {"data": "s"})]
    }


def test_the_relay_answers_every_step_as_the_real_server_does(exchanges):
    real, relay = exchanges
    assert list(real) == list(relay)
    for step in real:
        if step in KNOWN_DIFFERENCES:
            continue
        assert relay[step] == real[step], step


@pytest.mark.parametrize("step", sorted(KNOWN_DIFFERENCES))
def test_the_listed_differences_are_exactly_as_documented(exchanges, step):
    real, relay = exchanges
    assert (real[step], relay[step]) == KNOWN_DIFFERENCES[step]
