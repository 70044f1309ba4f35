"""A machine's frame: local coordinates out, site coordinates back exactly, the CRS transform
on /tf_static as tf2_msgs/TFMessage (both ROS versions), and what comes in another frame
refused with the reason in the link's status."""

from __future__ import annotations

import numpy as np
import pytest

from embank.bridge.errors import FrameError
from embank.bridge.frames import (
    TF_TYPE,
    RosFrame,
    StaticTransforms,
    crs_frame_id,
    ros_frame,
    tf_message,
    transforms_of,
)
from embank.bridge.gridmap import gridmap_from_msg, gridmap_msg
from embank.bridge.pose import pose_msg
from embank.bridge.service_link import ServiceRosLink
from embank.bridge.tiles import ReceivedMap
from embank.fabrication.machine import Pose2
from embank.terrain.elevation_map import ElevationMap
from embank.terrain.frame import MapFrame
from tests.support.rosmsg import check

LV95 = MapFrame(2683100.0, 1247200.0, 0.2, rows=90, cols=180, crs="EPSG:2056")


def test_the_crs_frame_is_named_after_the_crs():
    assert crs_frame_id("EPSG:2056") == "epsg_2056"
    assert crs_frame_id("epsg:32632") == "epsg_32632"
    assert crs_frame_id(None) == "site"
    assert crs_frame_id("2056") == "crs_2056"


def test_a_local_machine_frame_sits_at_the_sites_local_origin():
    frame = ros_frame(LV95)
    assert frame == RosFrame("map", (2683100.0, 1247200.0, 0.0), "epsg_2056")
    corner = MapFrame(2683100.7, 1247200.2, 0.2, rows=2, cols=2, crs="EPSG:2056")
    assert ros_frame(corner, frame_id="odom").offset_m == (2683100.0, 1247200.0, 0.0)
    assert ros_frame(LV95, coordinates="crs").offset_m == (0.0, 0.0, 0.0)


def test_bad_frames_are_refused_by_name():
    with pytest.raises(FrameError, match="frame_id"):
        RosFrame("1map")
    with pytest.raises(FrameError, match="coordinates"):
        ros_frame(LV95, coordinates="utm")  # type: ignore[arg-type]


def test_positions_go_out_local_and_come_back_as_the_same_site_floats():
    frame = ros_frame(LV95)
    rng = np.random.default_rng(1)
    xy = np.column_stack(
        [rng.uniform(2683090.0, 2683150.0, 1000), rng.uniform(1247190.0, 1247230.0, 1000)]
    )
    local = frame.xy_out(xy)
    assert local.min() > -11 and local.max() < 51
    assert np.array_equal(local + np.array(frame.offset_m[:2]), xy)
    for x, y in xy[:50]:
        assert frame.pose_in(frame.pose_out(Pose2(x, y, 0.5))) == Pose2(x, y, 0.5)


def test_a_map_goes_out_on_a_local_grid_and_comes_back_on_the_sites():
    site = MapFrame(2683100.4, 1247200.6, 0.2, rows=3, cols=4, crs="EPSG:2056")
    frame = ros_frame(site)
    desired = ElevationMap(site, np.arange(12, dtype=np.float64).reshape(3, 4) + 450.0)
    out = frame.map_out(desired)
    assert (out.frame.origin_x_m, out.frame.origin_y_m, out.frame.crs) == (
        pytest.approx(0.4, abs=1e-9),
        pytest.approx(0.6, abs=1e-9),
        None,
    )
    read = gridmap_from_msg(gridmap_msg({"elevation": out}, frame_id="map"))
    back = frame.map_in(read.map("elevation"), crs="EPSG:2056")
    assert back.frame == site
    assert np.array_equal(back.z_m, desired.z_m.astype(np.float32))


@pytest.mark.parametrize("version", [1, 2])
def test_the_transform_message_matches_tf2_msgs_and_reads_back(version):
    msg = tf_message([ros_frame(LV95)], ros_version=version, stamp_ns=5_000_000_001)
    assert check(msg, TF_TYPE[version], version) == []
    assert transforms_of(msg) == {"map": ("epsg_2056", (2683100.0, 1247200.0, 0.0))}


def test_a_machine_in_the_crs_frame_itself_needs_no_transform():
    in_crs = RosFrame("epsg_2056", (0.0, 0.0, 0.0), "epsg_2056")
    assert tf_message([in_crs], ros_version=1) == {"transforms": []}


def test_every_link_publishes_every_transform_of_its_service():
    shared = StaticTransforms()
    shared.add(ros_frame(LV95))
    shared.add(ros_frame(LV95, frame_id="heap2/map"))
    children = transforms_of(tf_message(shared.frames(), ros_version=1))
    assert sorted(children) == ["heap2/map", "map"]


def _link(got_poses: list, got_maps: list) -> ServiceRosLink:
    return ServiceRosLink(
        "ws://127.0.0.1:1",
        site="lv95",
        submit_survey=got_maps.append,
        pose_topic="/heap1/excavator/pose",
        submit_pose=got_poses.append,
        frame=ros_frame(LV95),
        crs="EPSG:2056",
    )


def test_a_pose_in_another_frame_is_refused_with_the_reason_in_the_status():
    poses: list[Pose2] = []
    link = _link(poses, [])
    link._on_pose(pose_msg(Pose2(18.0, 15.0, 0.0), frame_id="odom"))
    status = link.status()
    assert poses == [] and status.wrong_frame == 1 and not status.ok
    assert "'odom'" in status.last_error and "'map'" in status.last_error
    link._on_pose(pose_msg(Pose2(18.25, 15.5, 1.0), frame_id="map"))
    assert poses == [Pose2(2683118.25, 1247215.5, 1.0)]
    assert link.status().wrong_frame == 1 and "odom" not in (link.status().last_error or "")


def test_a_map_in_another_frame_is_refused_and_one_in_the_frame_lands_on_the_site():
    maps: list[ElevationMap] = []
    link = _link([], maps)
    local = ros_frame(LV95).map_out(ElevationMap(LV95, np.full(LV95.shape, 451.5)))
    for frame_id in ("epsg_2056", "map"):
        msg = gridmap_msg({"elevation": local}, frame_id=frame_id, stamp_ns=1)
        link._on_excavator_map(ReceivedMap(gridmap_from_msg(msg), None, 0))
    assert link.status().wrong_frame == 1
    assert len(maps) == 1 and maps[0].frame == LV95


def test_a_latched_pose_delivered_again_is_taken_once_and_a_new_stamp_again():
    """A latched pose reaches every new subscription (a reconnect, a restart): the stamp it
    had is taken once; an unstamped pose (stamp 0) is taken each time."""
    poses: list[Pose2] = []
    link = _link(poses, [])
    for stamp_ns in (5, 5, 6, 0, 0):
        link._on_pose(pose_msg(Pose2(18.0, 15.0, 0.0), stamp_ns=stamp_ns))
    assert len(poses) == 4  # 5, 6 and both unstamped
