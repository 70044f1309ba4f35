"""A machine's planar pose <-> geometry_msgs/PoseStamped, and a machine's topics."""

from __future__ import annotations

import json
import math

import pytest

from embank.bridge.errors import PoseError
from embank.bridge.pose import pose_from_msg, pose_msg
from embank.bridge.topics import topics_of
from embank.fabrication.machine import Pose2


def test_pose_round_trips_through_json_in_the_maps_frame():
    pose = Pose2(2600000.125, 1200000.5, -2.5)
    msg = json.loads(json.dumps(pose_msg(pose, ros_version=1, stamp_ns=4_000_000_002)))
    assert msg["header"] == {"seq": 0, "stamp": {"secs": 4, "nsecs": 2}, "frame_id": "map"}
    back = pose_from_msg(msg)
    assert (back.x_m, back.y_m) == (pose.x_m, pose.y_m)
    assert back.heading_rad == pytest.approx(-2.5, abs=1e-15)


def test_a_quarter_turn_is_the_quaternion_about_z_and_any_norm_gives_the_same_yaw():
    msg = pose_msg(Pose2(1.0, 2.0, math.pi / 2), ros_version=2)
    q = msg["pose"]["orientation"]
    half = math.pi / 4
    assert (q["x"], q["y"], q["z"], q["w"]) == (0.0, 0.0, math.sin(half), math.cos(half))
    msg["pose"]["orientation"] = {"x": 0.0, "y": 0.0, "z": 3.0, "w": 3.0}  # |q| = 3 sqrt(2)
    assert pose_from_msg(msg).heading_rad == pytest.approx(math.pi / 2, abs=1e-15)


def test_a_pose_in_another_frame_or_without_orientation_is_refused_naming_the_field():
    msg = pose_msg(Pose2(1.0, 2.0, 0.0))
    msg["header"]["frame_id"] = "odom"
    with pytest.raises(PoseError, match="header.frame_id must be 'map'.*got 'odom'"):
        pose_from_msg(msg)
    msg = pose_msg(Pose2(1.0, 2.0, 0.0))
    del msg["pose"]["orientation"]
    with pytest.raises(PoseError, match="no position or orientation"):
        pose_from_msg(msg)
    msg = pose_msg(Pose2(1.0, 2.0, 0.0))
    msg["pose"]["orientation"]["w"] = 0.0
    with pytest.raises(PoseError, match="zero quaternion"):
        pose_from_msg(msg)
    with pytest.raises(PoseError, match="must be finite"):
        pose_msg(Pose2(math.nan, 2.0, 0.0))


def test_a_machine_has_the_standard_topics_under_its_namespace():
    assert topics_of("/heap1") == {
        "desired": "/heap1/design/desired_elevation_map",
        "path": "/heap1/design/path",
        "excavator": "/heap1/excavator/elevation_map",
        "pose": "/heap1/excavator/pose",
        "progress": "/heap1/excavator/progress",
    }
    assert topics_of("")["desired"] == "/design/desired_elevation_map"
    with pytest.raises(ValueError, match="namespace must start and not end with '/'"):
        topics_of("heap1/")
