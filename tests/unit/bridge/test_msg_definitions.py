"""Every message we send and read, both ROS versions, against the upstream .msg files.

Sent: each GridMap (whole map and tiles, as the very text published), the design line's
nav_msgs/Path, the tile manifest, the worker's progress (std_msgs/String) and its pose
(geometry_msgs/PoseStamped). Read: our
decoders get messages made exactly to the definition and may look up no other field.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from embank.bridge.gridmap import GRIDMAP_TYPE, gridmap_from_msg, gridmap_msg, stamp_ns_of
from embank.bridge.path import PATH_TYPE, line_from_path_msg, path_msg
from embank.bridge.pose import POSE_TYPE, pose_from_msg, pose_msg
from embank.bridge.ros_client import STRING_TYPE
from embank.bridge.tiles import manifest_from_msg, manifest_msg, map_messages
from embank.fabrication.machine import Pose2
from embank.terrain.elevation_map import ElevationMap
from embank.terrain.frame import MapFrame
from embank.worker.ros import progress_msg
from embank.worker.sim import WorkerProgress
from tests.support.rosmsg import check, fields_of

FRAME = MapFrame(2600000.0, 1200000.0, 0.1, rows=30, cols=40)
VERSIONS = (1, 2)


def _layers():
    rng = np.random.default_rng(3)
    z = rng.normal(400.0, 1.0, FRAME.shape)
    z[3, 4] = np.nan
    m = ElevationMap(FRAME, z)
    return {"desired_elevation": m, "part": m.with_z(np.full(FRAME.shape, 2.0)), "elevation": m}


class Strict(dict):
    """A message that fails on any lookup of a key it does not have."""

    def __getitem__(self, key):
        if key not in self:
            raise AssertionError(f"the decoder read {key!r}, not a field here ({sorted(self)})")
        return wrap(super().__getitem__(key))

    def get(self, key, default=None):
        return self[key]


def wrap(value):
    if isinstance(value, dict):
        return Strict(value)
    if isinstance(value, list):
        return [wrap(v) for v in value]
    return value


def test_the_parser_reads_the_ros2_gridmap_header_at_the_top_and_ros1_in_info():
    assert [f.name for f in fields_of("grid_map_msgs/msg/GridMap", 2)][:2] == ["header", "info"]
    assert [f.name for f in fields_of("grid_map_msgs/GridMapInfo", 1)][0] == "header"
    assert [(f.name, f.type) for f in fields_of("std_msgs/Header", 2)] == [
        ("stamp", "builtin_interfaces/Time"),
        ("frame_id", "string"),
    ]


def test_a_field_the_definition_lacks_fails_the_check():
    msg = gridmap_msg(_layers(), ros_version=1, stamp_ns=5)
    msg["info"]["header"]["sec"] = 0
    msg["data"][0]["layout"]["dim"][0]["size"] = -1
    assert check(msg, GRIDMAP_TYPE[1], 1) == [
        "msg.info.header.sec: not a field of std_msgs/Header",
        "msg.data[0].layout.dim[0].size: uint32 needs an integer in [0, 4294967295], got -1",
    ]


@pytest.mark.parametrize("version", VERSIONS)
def test_every_gridmap_text_we_publish_matches_the_definition(version):
    whole = map_messages(_layers(), stamp_ns=1_700_000_000_123_456_789, ros_version=version)
    tiled = map_messages(
        _layers(), stamp_ns=2, ros_version=version, max_message_bytes=20_000, decimals=3
    )
    assert whole.whole_text is not None and len(tiled.tile_texts) >= 2
    for text in (whole.whole_text, *tiled.tile_texts):
        assert check(json.loads(text), GRIDMAP_TYPE[version], version) == []


@pytest.mark.parametrize("version", VERSIONS)
def test_the_design_line_path_matches_nav_msgs_path(version):
    line = np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 1.5]])
    msg = path_msg(line, ros_version=version, stamp_ns=3_000_000_007, z_m=[1.0, np.nan, 2.0])
    assert check(msg, PATH_TYPE[version], version) == []


@pytest.mark.parametrize("version", VERSIONS)
def test_manifest_and_progress_strings_match_std_msgs_string(version):
    manifest = map_messages(_layers(), stamp_ns=1, ros_version=version).manifest
    assert check(manifest_msg(manifest), STRING_TYPE[version], version) == []
    progress = progress_msg(WorkerProgress(2, active=True, done=False), cycles_run=0)
    assert check(progress, STRING_TYPE[version], version) == []


@pytest.mark.parametrize("version", VERSIONS)
def test_our_decoders_read_only_fields_of_the_definitions(version):
    layers = _layers()
    msg = json.loads(json.dumps(gridmap_msg(layers, ros_version=version, stamp_ns=9)))
    assert check(msg, GRIDMAP_TYPE[version], version) == []
    decoded = gridmap_from_msg(wrap(msg))
    assert decoded.stamp_ns == 9 and decoded.map("elevation").equals(layers["elevation"])
    path = path_msg([[0.0, 0.0], [3.0, 4.0]], ros_version=version, stamp_ns=11)
    assert check(path, PATH_TYPE[version], version) == []
    assert np.array_equal(line_from_path_msg(wrap(path)), [[0.0, 0.0], [3.0, 4.0]])
    assert stamp_ns_of(wrap(path)["header"]) == 11
    manifest = map_messages(layers, stamp_ns=1, ros_version=version).manifest
    assert manifest_from_msg(wrap(manifest_msg(manifest)))["stamp_ns"] == 1
    pose = pose_msg(Pose2(3.5, -1.25, 0.0), ros_version=version, stamp_ns=13)
    assert check(pose, POSE_TYPE[version], version) == []
    assert pose_from_msg(wrap(pose)) == Pose2(3.5, -1.25, 0.0)
