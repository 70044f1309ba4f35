"""The design line <-> nav_msgs/Path as rosbridge JSON (ROS 1 and ROS 2 headers).

Each vertex of the line (x, y in the map frame, ENU) becomes a PoseStamped whose yaw points
along the line (Sect. 2.3: the design line guides the machine's driving path); the last
vertex keeps the heading of the last segment. Heights go into position.z when given.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from embank.bridge.errors import PathError
from embank.bridge.gridmap import DEFAULT_FRAME_ID, header_msg

PATH_TYPE = {1: "nav_msgs/Path", 2: "nav_msgs/msg/Path"}


def _headings_rad(line_xy: np.ndarray) -> np.ndarray:
    if len(line_xy) < 2:
        return np.zeros(len(line_xy))
    d = np.diff(line_xy, axis=0)
    yaw = np.arctan2(d[:, 1], d[:, 0])
    return np.append(yaw, yaw[-1])


def path_msg(
    line_xy: ArrayLike,
    *,
    ros_version: int = 1,
    frame_id: str = DEFAULT_FRAME_ID,
    stamp_ns: int = 0,
    z_m: ArrayLike | None = None,
) -> dict[str, Any]:
    """nav_msgs/Path of a polyline.

    Parameters
    ----------
    line_xy : array-like of shape (N, 2), vertices in [m], N >= 1, finite.
    z_m : optional array of shape (N,), heights in [m] (NaN becomes 0).
    """
    xy = np.asarray(line_xy, dtype=np.float64)
    if xy.ndim != 2 or xy.shape[1] != 2 or len(xy) == 0:
        raise PathError(f"line_xy must have shape (N, 2) with N >= 1, got {xy.shape}")
    if not np.isfinite(xy).all():
        raise PathError("line_xy holds non-finite coordinates")
    z = (
        np.zeros(len(xy))
        if z_m is None
        else np.nan_to_num(np.asarray(z_m, dtype=np.float64), nan=0.0)
    )
    if z.shape != (len(xy),):
        raise PathError(f"z_m must have shape ({len(xy)},), got {z.shape}")
    header = header_msg(ros_version=ros_version, frame_id=frame_id, stamp_ns=stamp_ns)
    yaw = _headings_rad(xy)
    poses = [
        {
            "header": header,
            "pose": {
                "position": {"x": x, "y": y, "z": h},
                "orientation": {
                    "x": 0.0,
                    "y": 0.0,
                    "z": float(np.sin(a / 2)),
                    "w": float(np.cos(a / 2)),
                },
            },
        }
        for (x, y), h, a in zip(xy.tolist(), z.tolist(), yaw, strict=True)
    ]
    return {"header": header, "poses": poses}


def line_from_path_msg(msg: Mapping) -> np.ndarray:
    """The (N, 2) vertices of a nav_msgs/Path."""
    poses = msg.get("poses")
    if not isinstance(poses, list) or not poses:
        raise PathError("the path has no poses")
    try:
        xy = [(p["pose"]["position"]["x"], p["pose"]["position"]["y"]) for p in poses]
    except (KeyError, TypeError) as exc:
        raise PathError(f"a pose of the path has no position: {exc}") from exc
    out = np.asarray(xy, dtype=np.float64)
    if not np.isfinite(out).all():
        raise PathError("the path holds non-finite coordinates")
    return out
