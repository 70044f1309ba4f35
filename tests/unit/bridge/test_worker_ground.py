"""`embank worker --ground` with a GeoTIFF in the CRS (7-digit LV95 coordinates) on a machine
in local coordinates: the ground is moved into the machine's frame by the service's transform
on /tf_static, the worker waits (and says why) until it has it, and a ground that misses the
design's grid is refused naming both extents."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest

from embank.bridge.frames import placed_in_frame, ros_frame, tf_message, transforms_of
from embank.bridge.tiles import TileAssembler, map_messages
from embank.terrain.elevation_map import ElevationMap
from embank.terrain.frame import MapFrame
from embank.terrain.io import read_map, write_map
from embank.worker.ros import RosWorker
from embank.worker.sim import SimExcavator, WorkerError

LV95 = MapFrame(2683100.0, 1247200.0, 0.5, rows=4, cols=6, crs="EPSG:2056")
ORIGIN = (2683000.0, 1247000.0, 400.0)  # the site's local origin, not its grid's corner
LOCAL = MapFrame(100.0, 200.0, 0.5, rows=4, cols=6)  # LV95 less ORIGIN


def _ground(tmp_path) -> ElevationMap:
    """The ground as `embank worker --ground` reads it: a GeoTIFF in LV95."""
    z = 450.0 + 0.25 * np.arange(24.0).reshape(4, 6)
    path = write_map(ElevationMap(LV95, z), tmp_path / "ground.tif")
    return read_map(path)


def _tf() -> dict:
    return tf_message([ros_frame(LV95, origin_m=ORIGIN)], ros_version=1)


def test_a_ground_in_the_crs_is_placed_by_the_transform_exactly(tmp_path):
    ground = _ground(tmp_path)
    assert ground.frame == LV95  # the GeoTIFF keeps its CRS
    placed = placed_in_frame(ground, "map", transforms_of(_tf()))
    assert placed is not None and placed.frame == LOCAL
    np.testing.assert_array_equal(placed.z_m, ground.z_m - np.float32(400.0))
    assert placed_in_frame(ground, "map", {}) is None  # no transform yet
    assert placed_in_frame(ground, "epsg_2056", {}) is ground  # the CRS frame itself
    local = ElevationMap(LOCAL, ground.z_m)
    assert placed_in_frame(local, "map", {}) is local  # no CRS: taken as in the frame


class _Machine:
    """What RosWorker uses of a SimExcavator before its first mission."""

    def __init__(self, ground: ElevationMap):
        self.ground, self.mission, self.designs = ground, None, []

    def set_design(self, desired, part, line, *, revision, ground_hint):
        self.designs.append((desired, self.ground))


def _design() -> tuple:
    desired = ElevationMap.filled(LOCAL, 451.0 - 400.0)
    layers = {"desired_elevation": desired, "part": desired.with_z(np.ones(LOCAL.shape))}
    msgs = map_messages(layers, stamp_ns=7, revision=1, frame_id="map")
    assembler = TileAssembler()
    assembler.add_manifest(msgs.manifest)
    received = assembler.add_whole(json.loads(json.dumps(msgs.whole)))
    return received, np.array([[101.0, 201.0], [102.0, 201.0]])


def test_the_ros_worker_waits_for_the_transform_then_builds_on_the_placed_ground(tmp_path):
    ground = _ground(tmp_path)
    machine = _Machine(ground)
    worker = RosWorker(SimpleNamespace(ros_version=1), machine)
    worker._adopt(*_design())
    assert machine.designs == []
    assert "waiting for the transform from 'epsg_2056' to 'map'" in worker.last_error
    worker._on_tf(_tf())
    worker._adopt(*worker._take_design())  # the design kept for this
    ((desired, used),) = machine.designs
    assert used.frame == LOCAL == desired.frame
    np.testing.assert_array_equal(used.z_m, ground.z_m - np.float32(400.0))


def test_a_ground_that_misses_the_design_is_refused_naming_both_extents(tmp_path):
    machine = SimExcavator(ground=_ground(tmp_path))
    desired = ElevationMap.filled(LOCAL, 51.0)
    with pytest.raises(WorkerError) as refused:
        machine.set_design(desired, np.ones(LOCAL.shape), [[101.0, 201.0], [102.0, 201.0]])
    assert str(refused.value) == (
        "the ground (x 2683100.00..2683103.00 m, y 1247200.00..1247202.00 m, crs EPSG:2056) "
        "misses the design's grid (x 100.00..103.00 m, y 200.00..202.00 m): is one in CRS "
        "and the other in local coordinates?"
    )
