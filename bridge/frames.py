"""The frame a machine's messages are in, and the static transform that places it in the CRS.

A site's coordinates are those of its CRS (LV95 eastings of 7 digits, say). Sent as they are,
a viewer that draws through float32 (RViz's grid_map plugin) loses them to 0.25 m steps. So a
machine gets its maps, path and pose in its own frame (``frame_id``, default ``map``), either
local (site coordinates less the site's local origin, design.georef: small numbers, the
default) or in the CRS itself. The service publishes the transform from the CRS frame
(``epsg_2056``) to the machine's frame on ``/tf_static``::

    CRS frame "epsg_2056" --(translation = local origin, rotation identity)--> "map"
    p_crs = p_map + origin

Local positions are ``site - origin`` in float64 and come back as ``local + origin``: with a
whole-metre origin both are exact for every coordinate near the site (the difference of two
close floats is exact, and so is a sum whose true value is a float).
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, replace
from typing import Any, Literal

import numpy as np

from embank.bridge.errors import FrameError
from embank.bridge.gridmap import DEFAULT_FRAME_ID, header_msg
from embank.fabrication.machine import Pose2
from embank.schemas.machines import FRAME_ID_PATTERN
from embank.terrain.elevation_map import ElevationMap
from embank.terrain.frame import MapFrame

TF_STATIC_TOPIC = "/tf_static"
TF_TYPE = {1: "tf2_msgs/TFMessage", 2: "tf2_msgs/msg/TFMessage"}
SITE_FRAME_ID = "site"  # the parent frame of a site without a CRS
Coordinates = Literal["local", "crs"]


def crs_frame_id(crs: str | None) -> str:
    """The tf frame named after the CRS: "EPSG:2056" -> "epsg_2056"; "site" for none."""
    if not crs:
        return SITE_FRAME_ID
    name = re.sub(r"[^a-z0-9]+", "_", crs.strip().lower()).strip("_")
    if not name:
        raise FrameError(f"crs {crs!r} gives no frame name")
    return name if name[0].isalpha() else f"crs_{name}"


@dataclass(frozen=True)
class RosFrame:
    """Where a link's messages are: ``frame_id`` at ``offset_m`` (x, y, z) in site coordinates.

    A wire position is ``site - offset_m``; ``parent_frame_id`` is the CRS frame the
    transform on /tf_static hangs it from.
    """

    frame_id: str = DEFAULT_FRAME_ID
    offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    parent_frame_id: str = SITE_FRAME_ID

    def __post_init__(self) -> None:
        if not re.match(FRAME_ID_PATTERN, self.frame_id):
            raise FrameError(f"frame_id must match {FRAME_ID_PATTERN}, got {self.frame_id!r}")
        if len(self.offset_m) != 3 or not all(math.isfinite(v) for v in self.offset_m):
            raise FrameError(f"offset_m must be 3 finite numbers, got {self.offset_m!r}")

    # --- site -> wire ---------------------------------------------------------------------
    def map_out(self, elevation: ElevationMap) -> ElevationMap:
        """The map on the wire grid: the origin less the offset, the heights less its z (no
        CRS once moved: the numbers are local)."""
        f = elevation.frame
        frame = replace(
            f,
            origin_x_m=f.origin_x_m - self.offset_m[0],
            origin_y_m=f.origin_y_m - self.offset_m[1],
            crs=f.crs if self.offset_m == (0.0, 0.0, 0.0) else None,
        )
        z = elevation.z_m if self.offset_m[2] == 0 else elevation.z_m - self.offset_m[2]
        return ElevationMap(frame, z)

    def xy_out(self, xy_m: np.ndarray) -> np.ndarray:
        """(N, 2) site positions on the wire."""
        return np.asarray(xy_m, dtype=np.float64) - np.asarray(self.offset_m[:2])

    def pose_out(self, pose: Pose2) -> Pose2:
        return Pose2(pose.x_m - self.offset_m[0], pose.y_m - self.offset_m[1], pose.heading_rad)

    # --- wire -> site ---------------------------------------------------------------------
    def check_frame_id(self, frame_id: str, what: str) -> None:
        """FrameError naming both frames when a message came in another frame."""
        if frame_id != self.frame_id:
            raise FrameError(
                f"{what}: header.frame_id must be {self.frame_id!r} (the maps' frame), "
                f"got {frame_id!r}"
            )

    def frame_in(self, frame: MapFrame, *, crs: str | None) -> MapFrame:
        """A wire grid as a grid of the site (in the site's CRS)."""
        return replace(
            frame,
            origin_x_m=frame.origin_x_m + self.offset_m[0],
            origin_y_m=frame.origin_y_m + self.offset_m[1],
            crs=crs,
        )

    def map_in(self, elevation: ElevationMap, *, crs: str | None) -> ElevationMap:
        z = elevation.z_m if self.offset_m[2] == 0 else elevation.z_m + self.offset_m[2]
        return ElevationMap(self.frame_in(elevation.frame, crs=crs), z)

    def pose_in(self, pose: Pose2) -> Pose2:
        return Pose2(pose.x_m + self.offset_m[0], pose.y_m + self.offset_m[1], pose.heading_rad)

    # --- the transform --------------------------------------------------------------------
    @property
    def needs_transform(self) -> bool:
        """False only when the machine's frame is the CRS frame itself."""
        return self.frame_id != self.parent_frame_id


def ros_frame(
    site_frame: MapFrame,
    *,
    frame_id: str = DEFAULT_FRAME_ID,
    coordinates: Coordinates = "local",
    origin_m: Iterable[float] | None = None,
) -> RosFrame:
    """The frame of a machine of the site: local (offset = the site's local origin,
    design.georef, or origin_m) or in the CRS (offset 0)."""
    from embank.design.georef import local_origin_m

    if coordinates not in ("local", "crs"):
        raise FrameError(f"coordinates must be 'local' or 'crs', got {coordinates!r}")
    offset = (
        local_origin_m(site_frame, None if origin_m is None else list(origin_m))
        if coordinates == "local"
        else (0.0, 0.0, 0.0)
    )
    return RosFrame(frame_id, offset, crs_frame_id(site_frame.crs))


def transform_msg(frame: RosFrame, *, ros_version: int, stamp_ns: int = 0) -> dict[str, Any]:
    """geometry_msgs/TransformStamped from the CRS frame to the machine's frame."""
    x, y, z = frame.offset_m
    return {
        "header": header_msg(
            ros_version=ros_version, frame_id=frame.parent_frame_id, stamp_ns=stamp_ns
        ),
        "child_frame_id": frame.frame_id,
        "transform": {
            "translation": {"x": float(x), "y": float(y), "z": float(z)},
            "rotation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
        },
    }


def tf_message(
    frames: Iterable[RosFrame], *, ros_version: int, stamp_ns: int = 0
) -> dict[str, Any]:
    """tf2_msgs/TFMessage of the transforms of frames (one per child frame, in order)."""
    if ros_version not in (1, 2):
        raise FrameError(f"ros_version must be 1 or 2, got {ros_version!r}")
    return {
        "transforms": [
            transform_msg(f, ros_version=ros_version, stamp_ns=stamp_ns)
            for f in frames
            if f.needs_transform
        ]
    }


def transforms_of(msg: Mapping[str, Any]) -> dict[str, tuple[str, tuple[float, float, float]]]:
    """child frame -> (parent frame, translation) of a TFMessage (rotations must be identity)."""
    out = {}
    for t in msg.get("transforms") or []:
        rotation = t["transform"]["rotation"]
        if (rotation["x"], rotation["y"], rotation["z"]) != (0.0, 0.0, 0.0):
            raise FrameError(f"transform to {t['child_frame_id']!r} is rotated: {rotation}")
        v = t["transform"]["translation"]
        out[str(t["child_frame_id"])] = (
            str(t["header"]["frame_id"]),
            (float(v["x"]), float(v["y"]), float(v["z"])),
        )
    return out


Transforms = Mapping[str, tuple[str, tuple[float, float, float]]]  # what transforms_of gives


def placed_in_frame(
    elevation: ElevationMap, frame_id: str, transforms: Transforms
) -> ElevationMap | None:
    """A map in its CRS (a GeoTIFF's 7-digit coordinates) moved into frame_id by the
    transform from the CRS frame (``transforms_of`` a /tf_static message): site - offset;
    None while that transform is unknown. A map without a CRS is taken as in frame_id."""
    crs = elevation.frame.crs
    if crs is None or crs_frame_id(crs) == frame_id:
        return elevation
    known = transforms.get(frame_id)
    if known is None or known[0] != crs_frame_id(crs):
        return None
    return RosFrame(frame_id, known[1], known[0]).map_out(elevation)


class StaticTransforms:
    """The transforms one service publishes on /tf_static, shared by its links.

    rosbridge keeps one latched publisher per topic for all its clients, so a subscriber that
    comes late gets only the last TFMessage: every link publishes all transforms known.
    """

    def __init__(self) -> None:
        import threading

        self._lock = threading.Lock()
        self._frames: dict[str, RosFrame] = {}  # child frame id -> frame

    def add(self, frame: RosFrame) -> None:
        with self._lock:
            self._frames[frame.frame_id] = frame

    def frames(self) -> list[RosFrame]:
        with self._lock:
            return list(self._frames.values())
