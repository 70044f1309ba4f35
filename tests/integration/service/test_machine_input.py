"""A machine's messages through the service's ROS link (the local relay), checked like HTTP
input: each bad map, tile manifest, tile and pose is refused before any work, stores nothing,
counts as neither received nor a pose, and shows its reason in the machine's status, in
/readyz and in /metrics; poses over machine_pose_hz are coalesced, the newest kept."""

from __future__ import annotations

import functools
import json
import math
import os
import time
import tracemalloc

import numpy as np
import pytest
from svc_helpers import PAD, make_site, ramp_map, start_server, upload

from embank.bridge.gridmap import GRIDMAP_TYPE, gridmap_msg
from embank.bridge.pose import POSE_TYPE, pose_msg
from embank.bridge.ros_client import STRING_TYPE, RosClient
from embank.bridge.tiles import SCHEME, manifest_topic, tile_topic
from embank.fabrication.machine import Pose2
from embank.terrain.elevation_map import ElevationMap
from embank.terrain.frame import MapFrame
from tests.support.polling import wait_until
from tests.support.relay_topics import relay_topics

SITE = "machine-input"
NS = "/mi1"
MAPS = f"{NS}/excavator/elevation_map"
POSES = f"{NS}/excavator/pose"
POSE_HZ = 2.0
# the site (svc_helpers.FRAME) is 4 x 5 cells of 1 m from (0, 0), its local origin (0, 0);
# the machine's maps are 3 x 5 windows of it (the excavator role may send 19 cells)
GRID = MapFrame(0.0, 0.0, 1.0, rows=3, cols=5)
_wait = functools.partial(wait_until, deadline_s=20.0)


@pytest.fixture(scope="module")
def ros(tmp_path_factory):
    """(relay, server, admin client, excavator RosClient) with the site, a design and
    machine mi1 on NS, its link up."""
    from embank.bridge.relay import RelayThread

    relay = RelayThread().start()
    db = tmp_path_factory.mktemp("machine-input") / "mi.db"
    server = start_server(
        f"sqlite:///{db}",
        rosbridge_url=relay.url,
        machine_pose_hz=POSE_HZ,
        role_max_cells={"excavator": 19},
    )
    excavator = RosClient(relay.url).start()
    c = server.client(server.admin_token)
    try:
        make_site(c, SITE)
        assert upload(c, SITE, ramp_map()).status_code == 201
        design = c.post(f"/v1/sites/{SITE}/designs", json={"name": "d", "spec": {"pad": PAD}})
        body = {"name": "mi1", "ros_namespace": NS, "design_id": design.json()["id"]}
        assert c.post(f"/v1/sites/{SITE}/machines", json=body).status_code == 201
        body = {"name": "mi2", "ros_namespace": "/mi2", "design_id": design.json()["id"]}
        assert c.post(f"/v1/sites/{SITE}/machines", json=body).status_code == 201
        assert excavator.wait_connected()
        assert _wait(lambda: _link(c)["connected"] and _link(c, "mi2")["connected"])
        yield relay, server, c, excavator
    finally:
        excavator.stop()
        c.close()
        server.stop()
        relay.stop()


def _link(c, name: str = "mi1") -> dict:
    return c.get("/readyz").json()["checks"]["ros"]["machines"][name]


def _input(c, name: str = "mi1") -> dict:
    machines = c.get(f"/v1/sites/{SITE}/machines").json()
    return next(m["input"] for m in machines if m["name"] == name)


def _refused_metric(c, reason: str) -> float:
    for line in c.get("/metrics").text.splitlines():
        if line.startswith("embank_machine_input_refused_total{") and f'reason="{reason}"' in line:
            assert f'site="{SITE}"' in line
            return float(line.rsplit(" ", 1)[1])
    return 0.0


def _map_msg(frame: MapFrame = GRID, *, stamp_ns: int, **options) -> dict:
    z = np.full(frame.shape, 2.5)
    return gridmap_msg({"elevation": ElevationMap(frame, z)}, stamp_ns=stamp_ns, **options)


def _stamp() -> int:
    return time.time_ns()


def _spoiled(**info) -> dict:
    msg = _map_msg(stamp_ns=_stamp())
    msg["info"].update(info)
    return msg


def _refused_then(c, reason: str, send, says: str) -> None:
    """send() a bad message: refused for reason, named in the machine's status, /readyz
    and /metrics; nothing stored and nothing received."""
    before = _input(c)["refused"].get(reason, 0)
    send()
    assert _wait(lambda: _input(c)["refused"].get(reason, 0) == before + 1), _input(c)
    status = _input(c)
    assert status["last_refusal"]["reason"] == reason and says in status["last_refusal"]["detail"]
    link = _link(c)
    assert link["input_refused"][reason] == before + 1
    assert link["last_input_refusal"]["reason"] == reason and link["received"] == 0
    if reason != "survey":
        assert not link["ok"] and says in link["last_error"]
        assert c.get("/readyz").status_code == 503
    assert _refused_metric(c, reason) == before + 1
    assert c.get(f"/v1/sites/{SITE}/machines/mi1/surveys").json() == []
    assert len(c.get(f"/v1/sites/{SITE}/surveys").json()) == 1


def _publish_map(excavator, msg: dict) -> None:
    assert excavator.publish(MAPS, GRIDMAP_TYPE[1], msg)


def _publish_manifest(excavator, manifest: dict) -> None:
    assert excavator.publish(manifest_topic(MAPS), STRING_TYPE[1], {"data": json.dumps(manifest)})


BAD_MAPS = [
    ("frame", lambda: _map_msg(stamp_ns=_stamp(), frame_id="base_link"), "'base_link'"),
    ("resolution", lambda: _spoiled(resolution=0.0), "got 0.0"),
    ("resolution", lambda: _spoiled(resolution=-0.1), "got -0.1"),
    ("resolution", lambda: _spoiled(resolution=math.inf), "got inf"),
    ("resolution", lambda: _map_msg(MapFrame(0.0, 0.0, 0.5, 2, 4), stamp_ns=_stamp()), "1.0 m"),
    ("position", lambda: _spoiled(pose={"position": {"x": math.nan, "y": 2.0}}), "finite"),
    ("off_site", lambda: _map_msg(MapFrame(40.0, 0.0, 1.0, 3, 5), stamp_ns=_stamp()), "site"),
    # the whole site's 20 cells, over the excavator role's 19
    ("size", lambda: _map_msg(MapFrame(0.0, 0.0, 1.0, 4, 5), stamp_ns=_stamp()), "limit of 19"),
]


@pytest.mark.parametrize(
    ("reason", "make", "says"), BAD_MAPS, ids=[f"{c[0]}-{k}" for k, c in enumerate(BAD_MAPS)]
)
def test_a_bad_map_is_refused_with_its_reason_and_stores_nothing(ros, reason, make, says):
    _, _, c, excavator = ros
    _refused_then(c, reason, lambda: _publish_map(excavator, make()), says)


def test_a_bad_layout_is_refused(ros):
    _, _, c, excavator = ros
    msg = _map_msg(stamp_ns=_stamp())
    msg["data"][0]["layout"]["dim"].reverse()
    _refused_then(c, "layout", lambda: _publish_map(excavator, msg), "column_index")


def _manifest(rows: int, cols: int, tiles: list, *, stamp_ns: int) -> dict:
    """A tile manifest (bridge/tiles.py) of a rows x cols frame of 1 m cells at (0, 0)."""
    frame = {"origin_x_m": 0.0, "origin_y_m": 0.0, "resolution_m": 1.0, "rows": rows, "cols": cols}
    return {
        "scheme": SCHEME,
        "stamp_ns": stamp_ns,
        "revision": None,
        "layers": ["elevation"],
        "frame": frame,
        "tiles": tiles,
    }


def test_a_manifest_of_50000_tiles_is_refused_in_bounded_memory(ros):
    relay, _, c, excavator = ros
    manifest = _manifest(4, 5, [[0, 0, 1, 1]] * 50_000, stamp_ns=_stamp())
    assert len(json.dumps(manifest)) > 600_000
    tracemalloc.start()
    try:
        _refused_then(c, "manifest", lambda: _publish_manifest(excavator, manifest), "bytes")
        current, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    print(f"50,000-tile manifest: traced peak {peak / 1e6:.1f} MB, left {current / 1e6:.1f} MB")
    assert peak < 50e6 and current < 20e6
    assert tile_topic(MAPS, 49_999) not in relay_topics(relay)  # no tile topic was subscribed


def test_a_manifest_frame_of_20000_by_20000_with_one_tile_is_refused_unallocated(ros):
    _, _, c, excavator = ros
    stamp = _stamp()
    manifest = _manifest(20_000, 20_000, [[0, 0, 1, 1]], stamp_ns=stamp)

    def send() -> None:
        _publish_map_tile(
            excavator, 0, _map_msg(MapFrame(0.0, 19_999.0, 1.0, 1, 1), stamp_ns=stamp)
        )
        _publish_manifest(excavator, manifest)

    tracemalloc.start()
    try:
        _refused_then(c, "size", send, "400,000,000 cells")
        current, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    print(f"20000 x 20000 manifest: traced peak {peak / 1e6:.1f} MB, left {current / 1e6:.1f} MB")
    assert peak < 50e6


def _publish_map_tile(excavator, k: int, msg: dict) -> None:
    """Latched: the link subscribes to a tile's topic once a manifest names it."""
    assert excavator.publish(tile_topic(MAPS, k), GRIDMAP_TYPE[1], msg, latch=True)


def test_a_tile_that_does_not_fit_its_block_is_refused(ros):
    _, _, c, excavator = ros
    stamp = _stamp()
    manifest = _manifest(4, 4, [[0, 0, 2, 4], [2, 0, 2, 4]], stamp_ns=stamp)

    def send() -> None:
        _publish_map_tile(excavator, 0, _map_msg(MapFrame(0.0, 0.0, 1.0, 3, 5), stamp_ns=stamp))
        _publish_manifest(excavator, manifest)

    _refused_then(c, "tile", send, "3 x 5 cells, its block [0, 0, 2, 4] needs 2 x 4")


def test_poses_in_another_frame_or_off_the_site_are_refused_and_not_stored(ros):
    _, _, c, excavator = ros
    poses = lambda: c.get(f"/v1/sites/{SITE}/machines/mi1/poses").json()  # noqa: E731
    before = len(poses())

    def pose(frame_id: str, x: float) -> None:
        msg = pose_msg(Pose2(x, 2.0, 0.0), frame_id=frame_id, stamp_ns=_stamp())
        assert excavator.publish(POSES, POSE_TYPE[1], msg)

    _refused_then(c, "frame", lambda: pose("odom", 2.0), "'odom'")
    _refused_then(c, "off_site", lambda: pose("map", 2_683_118.0), "off the site")
    assert len(poses()) == before and _link(c)["poses"] == 0


def test_poses_over_the_rate_are_coalesced_over_ros_the_newest_kept(ros):
    _, _, c, excavator = ros
    url = f"/v1/sites/{SITE}/machines/mi1/poses"
    before = len(c.get(url).json())
    dropped = _input(c)["refused"].get("pose_rate", 0)
    sent = [Pose2(1.0 + 0.1 * k, 2.0, 0.0) for k in range(30)]
    started = time.monotonic()
    for p in sent:
        assert excavator.publish(POSES, POSE_TYPE[1], pose_msg(p, stamp_ns=_stamp()))
    assert _wait(lambda: _link(c)["poses"] == 30)
    elapsed_s = time.monotonic() - started
    last = (sent[-1].x_m, sent[-1].y_m)
    assert _wait(lambda: (c.get(url).json()[-1]["x_m"], c.get(url).json()[-1]["y_m"]) == last)
    stored = len(c.get(url, params={"after": 0}).json()) - before
    coalesced = _input(c)["refused"]["pose_rate"] - dropped
    assert stored + coalesced == 30, (stored, coalesced)
    assert POSE_HZ <= stored <= POSE_HZ * (1 + elapsed_s) + 1, (stored, elapsed_s)
    assert _refused_metric(c, "pose_rate") == _input(c)["refused"]["pose_rate"]


def test_poses_over_the_rate_are_coalesced_over_http_with_202(ros):
    _, _, c, _ = ros
    url = f"/v1/sites/{SITE}/machines/mi2/poses"
    started = time.monotonic()
    answers = [
        c.post(url, json={"x_m": 0.1 * k, "y_m": 1.0, "heading_rad": 0.0}) for k in range(30)
    ]
    elapsed_s = time.monotonic() - started
    codes = [r.status_code for r in answers]
    first_held = codes.index(202)
    assert codes[:first_held] == [201] * first_held and first_held >= int(POSE_HZ)
    held = answers[first_held].json()
    assert held["held"] is True and held["machine"] == "mi2"
    assert 0 < held["store_within_s"] <= 1 / POSE_HZ
    assert _wait(lambda: math.isclose(c.get(url).json()[-1]["x_m"], 2.9))
    stored = len(c.get(url).json())
    assert stored <= POSE_HZ * (1 + elapsed_s) + 1, (stored, elapsed_s)
    assert _input(c, "mi2")["refused"]["pose_rate"] == 30 - stored


def test_a_map_the_service_refuses_to_store_is_counted_as_survey_and_leaves_the_link_ok(ros):
    _, _, c, excavator = ros
    msg = _map_msg(stamp_ns=_stamp())
    msg["data"][0]["data"][7] = 3.0e38  # a lone absurd cell (the plausible heights' rule)
    # a pose that passes its checks first: the link is ok whichever test ran before on this
    # worker (pytest-xdist spreads the module's tests; one of them ends on a refused pose)
    good = pose_msg(Pose2(1.0, 2.0, 0.0), stamp_ns=_stamp())
    assert excavator.publish(POSES, POSE_TYPE[1], good)
    assert _wait(lambda: _link(c)["ok"]), _link(c)
    _refused_then(c, "survey", lambda: _publish_map(excavator, msg), "3.0e+38")
    assert _link(c)["ok"] and "3.0e+38" in _link(c)["last_error"]


def test_a_good_map_after_the_refusals_lands_and_the_link_is_ok_again(ros):
    _, _, c, excavator = ros
    _publish_map(excavator, _map_msg(stamp_ns=_stamp()))
    assert _wait(lambda: len(c.get(f"/v1/sites/{SITE}/machines/mi1/surveys").json()) == 1)
    assert _wait(lambda: _link(c)["ok"] and _link(c)["received"] == 1), _link(c)
    assert _input(c)["last_refusal"] is not None  # the record stays


@pytest.fixture(params=["sqlite"])
def served_ros(request, tmp_path):
    """A real `embank serve` under RLIMIT_AS (hostile_server.py) with a ROS link to a relay
    here, the site and machine mi1; (served, admin client, relay, excavator)."""
    from hostile_server import client_of, serve_hostile
    from svc_helpers import ENGINE, HERE

    from embank.bridge.relay import RelayThread

    relay = RelayThread().start()
    env = {
        "EMBANK_ROSBRIDGE_URL": relay.url,
        "EMBANK_DESIGN_ENGINE": ENGINE,
        "PYTHONPATH": os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")]),
    }
    excavator = RosClient(relay.url).start()
    try:
        for served in serve_hostile(request, tmp_path, env):
            with client_of(served) as c:
                make_site(c, SITE)
                assert upload(c, SITE, ramp_map()).status_code == 201
                spec = {"name": "d", "spec": {"pad": PAD}}
                design = c.post(f"/v1/sites/{SITE}/designs", json=spec).json()
                body = {"name": "mi1", "ros_namespace": NS, "design_id": design["id"]}
                assert c.post(f"/v1/sites/{SITE}/machines", json=body).status_code == 201
                assert excavator.wait_connected() and _wait(lambda: _link(c)["connected"])
                yield served, c, relay, excavator
    finally:
        excavator.stop()
        relay.stop()


def test_the_huge_manifests_leave_a_real_servers_memory_as_it_was(served_ros):
    served, c, _, excavator = served_ros
    many = _manifest(4, 5, [[0, 0, 1, 1]] * 50_000, stamp_ns=_stamp())
    stamp = _stamp()
    huge = _manifest(20_000, 20_000, [[0, 0, 1, 1]], stamp_ns=stamp)
    tile = _map_msg(MapFrame(0.0, 19_999.0, 1.0, 1, 1), stamp_ns=stamp)
    for reason, send in (
        ("manifest", lambda: _publish_manifest(excavator, many)),
        (
            "size",
            lambda: (_publish_map_tile(excavator, 0, tile), _publish_manifest(excavator, huge)),
        ),
    ):
        before_mib = served.rss_mib()
        served.reset_peak()
        send()
        refused = functools.partial(lambda why: _input(c)["refused"].get(why) == 1, reason)
        assert _wait(refused), (_input(c), served.errors())
        grown_mib = served.peak_mib() - before_mib
        print(f"{reason}: RSS {before_mib:.0f} MiB, peak +{grown_mib:.1f} MiB")
        assert grown_mib < 50, grown_mib
    assert c.get("/healthz").status_code == 200
