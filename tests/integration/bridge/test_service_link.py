"""RosClient maps and ServiceRosLink against the relay: exact maps, latch, throttle, outages."""

from __future__ import annotations

import socket
import threading

import numpy as np
import pytest

from embank.bridge.path import PATH_TYPE, line_from_path_msg
from embank.bridge.relay import RelayThread
from embank.bridge.ros_client import RosClient
from embank.bridge.service_link import ServiceRosLink
from embank.terrain.elevation_map import ElevationMap
from embank.terrain.frame import MapFrame
from tests.support.relay_topics import relay_topics

from .conftest import wait_until

FRAME = MapFrame(2600000.0, 1200000.0, 0.1, rows=40, cols=50, crs=None)
LINE = np.array([[2600001.0, 1200001.0], [2600003.0, 1200002.5], [2600004.5, 1200003.5]])


def _map(seed: float, frame: MapFrame = FRAME) -> ElevationMap:
    return ElevationMap.from_function(
        frame, lambda x, y: 400.0 + seed + 0.01 * (x - frame.origin_x_m)
    )


@pytest.fixture
def clients():
    made = []

    def _make(url: str, **options) -> RosClient:
        client = RosClient(url, **options).start()
        made.append(client)
        return client

    yield _make
    for client in made:
        client.stop()


@pytest.fixture
def links():
    made = []

    def _make(url: str, submit=lambda m: None, **options) -> ServiceRosLink:
        link = ServiceRosLink(url, site="demo", submit_survey=submit, **options).start()
        made.append(link)
        return link

    yield _make
    for link in made:
        link.stop()


def _received(client: RosClient, topic: str) -> list:
    got = []
    client.subscribe_map(topic, got.append, expect_manifest=True)
    return got


def test_whole_and_tiled_maps_cross_exactly(relay, clients):
    a, b = clients(relay.url), clients(relay.url)
    assert a.wait_connected() and b.wait_connected()
    got = _received(b, "/maps")
    rng = np.random.default_rng(0)
    small = ElevationMap(
        FRAME, np.where(rng.random(FRAME.shape) < 0.1, np.nan, rng.normal(400, 1, FRAME.shape))
    )
    assert a.publish_map("/maps", {"elevation": small}, revision=1)
    assert wait_until(lambda: len(got) == 1)
    assert got[0].maps.map().equals(small) and got[0].revision == 1 and got[0].tile_count == 0
    assert a.publish_map("/maps", {"elevation": small}, revision=2, max_message_bytes=10_000)
    assert wait_until(lambda: len(got) == 2)
    assert got[1].maps.map().equals(small) and got[1].revision == 2 and got[1].tile_count > 1


def test_a_four_million_cell_map_crosses_intact_in_tiles_under_8_mb(relay, clients):
    a, b = clients(relay.url), clients(relay.url)
    assert a.wait_connected() and b.wait_connected()
    got = _received(b, "/big_map")
    frame = MapFrame(0.0, 0.0, 0.05, rows=2000, cols=2000)
    big = ElevationMap(frame, np.random.default_rng(1).normal(400.0, 2.0, frame.shape))
    assert a.publish_map("/big_map", {"elevation": big}, revision=9)
    assert wait_until(lambda: len(got) == 1, deadline_s=60)
    # about 10 bytes a cell as sent: 20 MB in runs of whole rows under 8 MB each
    assert got[0].tile_count == 5 and got[0].maps.map().equals(big)


def test_link_publishes_the_revision_latched_with_its_design_line(relay, links, clients):
    link = links(relay.url)
    desired = _map(1.0)
    part = np.zeros(FRAME.shape, dtype=np.uint8)
    part[10:20, :] = 2
    link.publish_revision(desired, LINE, revision=3, part=part)
    assert wait_until(lambda: link.status().published_revision == 3)
    late = clients(relay.url)
    got = _received(late, "/design/desired_elevation_map")
    paths = []
    late.subscribe("/design/path", PATH_TYPE[1], paths.append)
    assert wait_until(lambda: got and paths)
    assert got[0].revision == 3
    assert got[0].maps.map("desired_elevation").equals(desired)
    assert np.array_equal(got[0].maps.layers["part"], part.astype(np.float32))
    assert np.array_equal(line_from_path_msg(paths[0]), LINE)
    status = link.status()
    assert status.connected and status.published == 1 and status.url == relay.url


def test_excavator_maps_become_surveys_throttled(relay, links, clients):
    surveys, lock = [], threading.Lock()

    def submit(m):
        with lock:
            surveys.append(m)

    link = links(relay.url, submit=submit, throttle_ms=300)
    machine = clients(relay.url)
    assert machine.wait_connected() and wait_until(lambda: link.status().connected)
    assert wait_until(lambda: "/excavator/elevation_map/tiles" in relay_topics(relay))
    for k in range(8):
        machine.publish_map("/excavator/elevation_map", {"elevation": _map(float(k))})
    assert wait_until(lambda: surveys and surveys[-1].equals(_map(7.0)))
    assert len(surveys) <= 3  # a burst of 8 collapses to the newest at the throttle pace
    assert link.status().received == len(surveys)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_no_revision_is_lost_while_rosbridge_is_away(links, clients):
    port = _free_port()
    url = f"ws://127.0.0.1:{port}"
    link = links(url, initial_delay_s=0.2, max_delay_s=0.5)
    link.publish_revision(_map(1.0), LINE, revision=1)
    link.publish_revision(_map(2.0), LINE, revision=2)
    assert not link.status().connected and link.status().latest_revision == 2
    first = RelayThread(port=port).start()
    try:
        worker = clients(url, initial_delay_s=0.2, max_delay_s=0.5)
        got = _received(worker, "/design/desired_elevation_map")
        assert wait_until(lambda: got and got[-1].revision == 2)
        assert got[-1].maps.map("desired_elevation").equals(_map(2.0))
    finally:
        first.stop()
    assert wait_until(lambda: not link.status().connected, deadline_s=5)
    link.publish_revision(_map(3.0), LINE, revision=3)
    second = RelayThread(port=port).start()
    try:
        assert wait_until(lambda: got[-1].revision == 3, deadline_s=20)
        assert got[-1].maps.map("desired_elevation").equals(_map(3.0))
        assert wait_until(lambda: link.status().published_revision == 3, deadline_s=5)
        assert link.status().reconnects >= 1
    finally:
        second.stop()


def test_ros2_layout_and_type_names_cross_the_relay(relay, clients):
    a, b = clients(relay.url, ros_version=2), clients(relay.url, ros_version=2)
    assert a.wait_connected() and b.wait_connected()
    got = _received(b, "/ros2_map")
    raw = []
    b.subscribe("/ros2_map", "grid_map_msgs/msg/GridMap", raw.append)
    assert a.publish_map("/ros2_map", {"elevation": _map(4.0)}, revision=2)
    assert wait_until(lambda: got and raw)
    assert got[0].maps.map().equals(_map(4.0)) and got[0].revision == 2
    assert "header" in raw[0] and "header" not in raw[0]["info"]
    assert set(raw[0]["header"]["stamp"]) == {"sec", "nanosec"}
