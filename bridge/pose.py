"""A machine's planar pose <-> geometry_msgs/PoseStamped as rosbridge JSON (ROS 1 and ROS 2).

The pose lies in the maps' frame (``map``, site coordinates, ENU): position x east and y north
in [m], the heading a yaw about z (0 = east, counter-clockwise) carried as the quaternion
(0, 0, sin(yaw / 2), cos(yaw / 2)). A worker publishes it on ``<ns>/excavator/pose``
(bridge/topics.py); the service stores it as the machine's pose.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from embank.bridge.errors import PoseError
from embank.bridge.gridmap import DEFAULT_FRAME_ID, header_msg
from embank.fabrication.machine import Pose2

POSE_TYPE = {1: "geometry_msgs/PoseStamped", 2: "geometry_msgs/msg/PoseStamped"}


def pose_msg(
    pose: Pose2, *, ros_version: int = 1, frame_id: str = DEFAULT_FRAME_ID, stamp_ns: int = 0
) -> dict[str, Any]:
    """geometry_msgs/PoseStamped of a planar pose (z = 0)."""
    if not all(math.isfinite(v) for v in (pose.x_m, pose.y_m, pose.heading_rad)):
        raise PoseError(f"the pose must be finite, got {pose}")
    half = pose.heading_rad / 2
    return {
        "header": header_msg(ros_version=ros_version, frame_id=frame_id, stamp_ns=stamp_ns),
        "pose": {
            "position": {"x": float(pose.x_m), "y": float(pose.y_m), "z": 0.0},
            "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(half), "w": math.cos(half)},
        },
    }


def pose_from_msg(msg: Mapping, *, frame_id: str = DEFAULT_FRAME_ID) -> Pose2:
    """The planar pose of a PoseStamped in frame_id: position and the yaw of its orientation.

    Raises PoseError for another frame, a missing or non-finite field, or a zero quaternion.
    """
    frame = (msg.get("header") or {}).get("frame_id", "")
    if frame != frame_id:
        raise PoseError(f"header.frame_id must be {frame_id!r} (the maps' frame), got {frame!r}")
    try:
        position, q = msg["pose"]["position"], msg["pose"]["orientation"]
        x, y = float(position["x"]), float(position["y"])
        qx, qy, qz, qw = (float(q[k]) for k in ("x", "y", "z", "w"))
    except (KeyError, TypeError, ValueError) as exc:
        raise PoseError(f"the pose has no position or orientation: {exc!r}") from None
    if not all(math.isfinite(v) for v in (x, y, qx, qy, qz, qw)):
        raise PoseError("the pose holds non-finite numbers")
    if qx == qy == qz == qw == 0.0:
        raise PoseError("pose.orientation is the zero quaternion")
    # the yaw of the ZYX Euler angles, written so that any norm of q cancels in atan2
    yaw = math.atan2(2 * (qw * qz + qx * qy), qw * qw + qx * qx - qy * qy - qz * qz)
    return Pose2(x, y, yaw)
