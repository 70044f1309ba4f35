"""The relay speaks rosbridge v2 to roslibpy: topics, latch, throttle, services, status."""

from __future__ import annotations

import contextlib
import json
import threading
import time
import uuid

import pytest
import roslibpy
from websockets.sync.client import connect as ws_connect

from embank.bridge.relay import RelayThread

from .conftest import wait_until


def _collector():
    got, lock = [], threading.Lock()

    def callback(message):
        with lock:
            got.append(dict(message))

    return got, callback


def test_subscriber_receives_messages_in_publish_order(relay, connect):
    a, b = connect(relay.port), connect(relay.port)
    got, callback = _collector()
    roslibpy.Topic(b, "/order", "std_msgs/Int32").subscribe(callback)
    assert wait_until(lambda: "/order" in relay_topics(a))
    pub = roslibpy.Topic(a, "/order", "std_msgs/Int32")
    for k in range(20):
        pub.publish(roslibpy.Message({"data": k}))
    assert wait_until(lambda: len(got) == 20)
    assert [m["data"] for m in got] == list(range(20))


def relay_topics(ros) -> list[str]:
    return roslibpy.Ros.get_topics(ros)


def _settled(publisher, listener) -> None:
    """Wait until the relay has handled every op both clients sent so far and has sent the
    listener everything those ops make it send: the listener subscribes to a fresh topic and
    the publisher publishes there until the listener hears it (the relay handles each
    client's ops in order and sends each client its frames in order)."""
    name = f"/settled_{uuid.uuid4().hex[:8]}"
    heard = threading.Event()
    roslibpy.Topic(listener, name, "std_msgs/Empty").subscribe(lambda _: heard.set())
    marker = roslibpy.Topic(publisher, name, "std_msgs/Empty")
    assert wait_until(lambda: marker.publish({}) or heard.is_set())


def test_latched_message_is_replayed_to_a_late_subscriber_only_when_latched(relay, connect):
    a, b = connect(relay.port), connect(relay.port)
    roslibpy.Topic(a, "/latched", "std_msgs/String", latch=True).publish({"data": "kept"})
    roslibpy.Topic(a, "/plain", "std_msgs/String").publish({"data": "gone"})
    assert wait_until(lambda: {"/latched", "/plain"} <= set(relay_topics(a)))
    latched, on_latched = _collector()
    plain, on_plain = _collector()
    roslibpy.Topic(b, "/latched", "std_msgs/String").subscribe(on_latched)
    roslibpy.Topic(b, "/plain", "std_msgs/String").subscribe(on_plain)
    assert wait_until(lambda: latched == [{"data": "kept"}])
    _settled(a, b)
    assert plain == []


def test_latched_message_goes_when_its_publisher_leaves(relay, connect):
    a, b = connect(relay.port), connect(relay.port)
    roslibpy.Topic(a, "/leaving", "std_msgs/String", latch=True).publish({"data": "x"})
    # a's service goes in the same step as a's publishers when a leaves: a probe of that step
    roslibpy.Service(a, "/leaving_probe", "std_srvs/Trigger").advertise(lambda req, resp: True)
    assert wait_until(lambda: "/leaving_probe" in b.get_services())
    a.close()
    assert wait_until(lambda: "/leaving_probe" not in b.get_services())
    got, callback = _collector()
    roslibpy.Topic(b, "/leaving", "std_msgs/String").subscribe(callback)
    _settled(b, b)
    assert got == []


def test_throttle_without_queue_drops_messages_inside_the_window(relay, connect):
    a, b = connect(relay.port), connect(relay.port)
    got, callback = _collector()
    roslibpy.Topic(b, "/burst", "std_msgs/Int32", throttle_rate=60_000).subscribe(callback)
    assert wait_until(lambda: "/burst" in relay_topics(a))
    pub = roslibpy.Topic(a, "/burst", "std_msgs/Int32")
    for k in range(10):
        pub.publish({"data": k})
    assert wait_until(lambda: len(got) >= 1)
    time.sleep(0.3)
    assert got == [{"data": 0}]


def test_throttle_with_queue_delivers_the_newest_at_the_throttle_pace(relay, connect):
    a, b = connect(relay.port), connect(relay.port)
    got, callback = _collector()
    topic = roslibpy.Topic(b, "/queued", "std_msgs/Int32", throttle_rate=300, queue_length=1)
    topic.subscribe(callback)
    assert wait_until(lambda: "/queued" in relay_topics(a))
    pub = roslibpy.Topic(a, "/queued", "std_msgs/Int32")
    for k in range(10):
        pub.publish({"data": k})
    assert wait_until(lambda: got and got[-1] == {"data": 9})
    time.sleep(0.4)
    assert 1 <= len(got) <= 2 and got[-1] == {"data": 9}


def test_unsubscribed_client_receives_nothing_more(relay, connect):
    a, b = connect(relay.port), connect(relay.port)
    got, callback = _collector()
    sub = roslibpy.Topic(b, "/unsub", "std_msgs/Int32")
    sub.subscribe(callback)
    pub = roslibpy.Topic(a, "/unsub", "std_msgs/Int32")
    assert wait_until(lambda: "/unsub" in relay_topics(a))
    pub.publish({"data": 1})
    assert wait_until(lambda: got == [{"data": 1}])
    sub.unsubscribe()
    _settled(a, b)
    pub.publish({"data": 2})
    _settled(a, b)
    assert got == [{"data": 1}]


def test_service_call_is_served_by_the_advertising_client(relay, connect):
    a, b = connect(relay.port), connect(relay.port)

    def add(request, response):
        response["sum"] = request["a"] + request["b"]
        return True

    roslibpy.Service(a, "/add_two_ints", "rospy_tutorials/AddTwoInts").advertise(add)
    assert wait_until(lambda: "/add_two_ints" in b.get_services())
    client = roslibpy.Service(b, "/add_two_ints", "rospy_tutorials/AddTwoInts")
    assert client.call(roslibpy.ServiceRequest({"a": 2, "b": 40}), timeout=5) == {"sum": 42}


def test_failed_and_missing_services_answer_result_false(relay, connect):
    a, b = connect(relay.port), connect(relay.port)
    roslibpy.Service(a, "/refuse", "std_srvs/Trigger").advertise(lambda req, resp: False)
    assert wait_until(lambda: "/refuse" in b.get_services())
    with pytest.raises(roslibpy.core.ServiceException):
        roslibpy.Service(b, "/refuse", "std_srvs/Trigger").call(
            roslibpy.ServiceRequest(), timeout=5
        )
    with pytest.raises(roslibpy.core.ServiceException, match="does not exist"):
        roslibpy.Service(b, "/missing", "std_srvs/Trigger").call(
            roslibpy.ServiceRequest(), timeout=5
        )


ASK_FOR_STATUS = json.dumps({"op": "set_level", "level": "error"})


def _raw_status(url: str, frame: str) -> dict:
    with ws_connect(url) as ws:
        ws.send(ASK_FOR_STATUS)
        ws.send(frame)
        return json.loads(ws.recv(timeout=5))


@pytest.mark.parametrize(
    ("frame", "fragment"),
    [
        ("{not json", "malformed JSON"),
        ('{"op": "fly"}', "unknown operation"),
        ('{"op": "publish", "msg": {}}', "'topic'"),
        ('{"op": "advertise", "topic": "/t"}', "'type'"),
        ('{"op": "service_response", "id": "nobody", "values": {}}', "no call is waiting"),
        ('{"op": "subscribe", "topic": "/t", "throttle_rate": "fast"}', "invalid field"),
        ('{"op": "publish", "topic": "/t", "msg": [1]}', "'msg' must be an object"),
    ],
)
def test_bad_operations_get_a_status_error_once_the_client_asks(relay, frame, fragment):
    status = _raw_status(relay.url, frame)
    assert status["op"] == "status" and status["level"] == "error"
    assert fragment in status["msg"]


def test_type_clash_on_advertise_gets_a_status_error(relay):
    with ws_connect(relay.url) as ws:
        ws.send(ASK_FOR_STATUS)
        ws.send(json.dumps({"op": "advertise", "topic": "/typed", "type": "std_msgs/String"}))
        ws.send(
            json.dumps({"op": "advertise", "topic": "/typed", "type": "std_msgs/Int32", "id": "a2"})
        )
        status = json.loads(ws.recv(timeout=5))
    assert status["id"] == "a2" and "already has type std_msgs/String" in status["msg"]


def test_malformed_and_dying_clients_do_not_disturb_others(relay, connect):
    a, b = connect(relay.port), connect(relay.port)
    got, callback = _collector()
    roslibpy.Topic(b, "/robust", "std_msgs/Int32").subscribe(callback)
    pub = roslibpy.Topic(a, "/robust", "std_msgs/Int32")
    assert wait_until(lambda: "/robust" in relay_topics(a))
    with ws_connect(relay.url) as bad:
        bad.send("\x00garbage")
        bad.send(b"\x01\x02binary")
        bad.send(json.dumps({"op": "subscribe", "topic": "/robust"}))
    pub.publish({"data": 7})
    assert wait_until(lambda: got == [{"data": 7}])


def test_a_ten_megabyte_message_crosses_intact(relay, connect):
    a, b = connect(relay.port), connect(relay.port)
    done = threading.Event()
    got = []
    roslibpy.Topic(b, "/big", "std_msgs/Float32MultiArray").subscribe(
        lambda m: (got.append(m["data"]), done.set())
    )
    assert wait_until(lambda: "/big" in relay_topics(a))
    data = [float(k) + 0.123456789 for k in range(600_000)]
    assert len(json.dumps({"data": data})) > 10_000_000
    roslibpy.Topic(a, "/big", "std_msgs/Float32MultiArray").publish({"data": data})
    assert done.wait(30)
    assert got[0] == data


def test_a_dropped_client_reconnects_and_resubscribes(relay, connect):
    from twisted.internet import reactor

    a, b = connect(relay.port), connect(relay.port)
    got, callback = _collector()
    roslibpy.Topic(b, "/again", "std_msgs/Int32").subscribe(callback)
    pub = roslibpy.Topic(a, "/again", "std_msgs/Int32", latch=True)
    pub.publish({"data": 1})
    assert wait_until(lambda: got == [{"data": 1}])
    reactor.callFromThread(b.factory._proto.transport.abortConnection)
    assert wait_until(lambda: not b.is_connected, deadline_s=5)
    # roslibpy re-sends its subscribe about 1 s after reconnecting: the latch replays 1.
    assert wait_until(lambda: len(got) == 2, deadline_s=15)
    pub.publish({"data": 2})
    assert wait_until(lambda: got == [{"data": 1}, {"data": 1}, {"data": 2}])


def test_clients_come_back_after_the_relay_is_killed_and_restarted(connect):
    first = RelayThread().start()
    port = first.port
    a, b = connect(port), connect(port)
    got, callback = _collector()
    roslibpy.Topic(b, "/restart", "std_msgs/Int32").subscribe(callback)
    pub = roslibpy.Topic(a, "/restart", "std_msgs/Int32")
    assert wait_until(lambda: "/restart" in relay_topics(a))
    pub.publish({"data": 1})
    assert wait_until(lambda: got == [{"data": 1}])
    first.stop()
    assert wait_until(lambda: not a.is_connected and not b.is_connected, deadline_s=5)
    second = RelayThread(port=port).start()
    try:
        assert wait_until(lambda: a.is_connected and b.is_connected, deadline_s=15)
        assert wait_until(lambda: "/restart" in relay_topics(a) and "/restart" in relay_topics(b))
        # the subscribe is re-sent about 1 s after reconnecting; publish until it lands
        assert wait_until(lambda: pub.publish({"data": 2}) or got[-1] == {"data": 2}, poll_s=0.2)
    finally:
        second.stop()


def test_a_call_whose_provider_leaves_answers_result_false(relay, connect):
    b = connect(relay.port)
    with ws_connect(relay.url) as provider:
        provider.send(
            json.dumps({"op": "advertise_service", "service": "/slow", "type": "std_srvs/Trigger"})
        )
        assert wait_until(lambda: "/slow" in b.get_services())
        answers = []
        roslibpy.Service(b, "/slow", "std_srvs/Trigger").call(
            roslibpy.ServiceRequest(), answers.append, lambda err: answers.append(("error", err))
        )
        request = json.loads(provider.recv(timeout=5))
        assert request["op"] == "call_service" and request["service"] == "/slow"
    assert wait_until(lambda: answers == [("error", "the service provider disconnected")])


def test_set_level_none_silences_status_messages(relay):
    with ws_connect(relay.url) as ws:
        ws.send(json.dumps({"op": "set_level", "level": "none"}))
        ws.send('{"op": "fly"}')
        ws.send(json.dumps({"op": "set_level", "level": "error"}))
        ws.send('{"op": "swim"}')
        status = json.loads(ws.recv(timeout=5))
    assert "'swim'" in status["msg"]


def test_a_frame_over_the_limit_closes_only_its_own_connection():
    from websockets.exceptions import ConnectionClosed

    with RelayThread(max_frame_bytes=100_000) as small, ws_connect(small.url) as other:
        with ws_connect(small.url) as big, pytest.raises(ConnectionClosed) as closed:
            big.send(json.dumps({"op": "publish", "topic": "/x", "msg": {"data": "a" * 200_000}}))
            big.recv(timeout=5)
        assert closed.value.rcvd is not None and closed.value.rcvd.code == 1009
        other.send(ASK_FOR_STATUS)
        other.send('{"op": "fly"}')
        assert json.loads(other.recv(timeout=5))["op"] == "status"


def test_a_second_subscriber_in_one_client_also_gets_the_latched_message(relay, connect):
    a, b = connect(relay.port), connect(relay.port)
    roslibpy.Topic(a, "/latched_twice", "std_msgs/String", latch=True).publish({"data": "kept"})
    assert wait_until(lambda: "/latched_twice" in relay_topics(b))
    first, on_first = _collector()
    roslibpy.Topic(b, "/latched_twice", "std_msgs/String").subscribe(on_first)
    assert wait_until(lambda: first == [{"data": "kept"}])
    second, on_second = _collector()
    roslibpy.Topic(b, "/latched_twice", "std_msgs/String").subscribe(on_second)
    assert wait_until(lambda: second and second[-1] == {"data": "kept"})


def test_without_set_level_errors_go_to_rosout_agg_only_as_rosbridge_logs_them(relay):
    with ws_connect(relay.url) as quiet, ws_connect(relay.url) as watcher:
        watcher.send(
            json.dumps({"op": "subscribe", "topic": "/rosout_agg", "type": "rosgraph_msgs/Log"})
        )
        logs = []

        def heard() -> bool:  # the relay logs only once the watcher's subscribe is in
            quiet.send(json.dumps({"op": "fly", "id": "f1"}))
            with contextlib.suppress(TimeoutError):
                logs.append(json.loads(watcher.recv(timeout=0.05)))
            return bool(logs)

        assert wait_until(heard)
        log = logs[0]
        with pytest.raises(TimeoutError):
            quiet.recv(timeout=0.5)
    assert log["topic"] == "/rosout_agg" and log["msg"]["level"] == 8
    assert log["msg"]["msg"].endswith("[id: f1] unknown operation 'fly'")


def test_both_type_name_spellings_name_one_topic_type(relay):
    with ws_connect(relay.url) as ws:
        ws.send(ASK_FOR_STATUS)
        ws.send(json.dumps({"op": "advertise", "topic": "/spelled", "type": "std_msgs/String"}))
        ws.send(json.dumps({"op": "subscribe", "topic": "/spelled", "type": "std_msgs/msg/String"}))
        ws.send(json.dumps({"op": "publish", "topic": "/spelled", "msg": {"data": "x"}}))
        got = json.loads(ws.recv(timeout=5))
    assert got == {"op": "publish", "topic": "/spelled", "msg": {"data": "x"}}
