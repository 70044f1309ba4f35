"""The ROS topics of one machine, under its namespace (Fig. 2).

The service publishes a machine's revisions on ``desired`` (GridMap, whole or tiled) and
``path`` (nav_msgs/Path); the machine publishes what it sees on ``excavator`` (GridMap),
where it stands on ``pose`` (geometry_msgs/PoseStamped, bridge/pose.py) and how far it is on
``progress`` (std_msgs/String JSON). The empty namespace gives the standard topics of a
site link (``/design/desired_elevation_map``, ...).
"""

from __future__ import annotations


def topics_of(namespace: str = "") -> dict[str, str]:
    """Topic names by role ("desired", "path", "excavator", "pose", "progress")."""
    if namespace and (not namespace.startswith("/") or namespace.endswith("/")):
        raise ValueError(f"namespace must start and not end with '/', got {namespace!r}")
    return {
        "desired": f"{namespace}/design/desired_elevation_map",
        "path": f"{namespace}/design/path",
        "excavator": f"{namespace}/excavator/elevation_map",
        "pose": f"{namespace}/excavator/pose",
        "progress": f"{namespace}/excavator/progress",
    }
