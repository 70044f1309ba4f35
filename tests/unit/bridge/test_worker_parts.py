"""The worker's pure pieces: reading a design message, progress JSON, ground filling."""

from __future__ import annotations

import json
import threading
from types import SimpleNamespace

import numpy as np
import pytest

from embank.bridge.tiles import TileAssembler, map_messages
from embank.fabrication.mission import MissionProgress
from embank.terrain.elevation_map import ElevationMap
from embank.terrain.frame import MapFrame
from embank.worker.ros import RosWorker, design_of, progress_msg
from embank.worker.sim import (
    SimExcavator,
    WorkerError,
    WorkerProgress,
    dig_once,
    filled_ground,
    soil_changed,
)

FRAME = MapFrame(0.0, 0.0, 0.5, rows=3, cols=4)


def _received(layers):
    msgs = map_messages(layers, stamp_ns=1, revision=5)
    assembler = TileAssembler()
    assembler.add_manifest(msgs.manifest)
    return assembler.add_whole(json.loads(json.dumps(msgs.whole)))


def test_design_message_gives_desired_part_and_ground():
    desired = ElevationMap.filled(FRAME, 2.0)
    part = np.array([[0, 1, 2, 3], [4, 0, 1, 2], [3, 4, 0, 1]], dtype=np.uint8)
    ground = ElevationMap.filled(FRAME, 1.5)
    received = _received(
        {"desired_elevation": desired, "part": desired.with_z(part), "elevation": ground}
    )
    got_desired, got_part, got_ground = design_of(received)
    assert got_desired.equals(desired) and got_ground.equals(ground)
    assert got_part.dtype == np.uint8 and np.array_equal(got_part, part)
    assert received.revision == 5


def test_design_message_without_part_or_ground_gives_none():
    _, part, ground = design_of(_received({"desired_elevation": ElevationMap.filled(FRAME, 2.0)}))
    assert part is None and ground is None


MISSION = MissionProgress(
    cycles=12,
    volume_moved_m3=3.25,
    mean_error_m=float("nan"),
    mean_error_map_m=0.125,
    machine_hours={"dig": 0.5, "total": 0.75},
    driving_m=8.0,
    lost_m3=0.0625,
)


def test_progress_message_is_flat_json_with_nan_as_null():
    msg = progress_msg(WorkerProgress(3, active=True, done=False, mission=MISSION), cycles_run=5)
    assert json.loads(msg["data"]) == {
        "revision": 3,
        "active": True,
        "done": False,
        "cycles": 12,
        "volume_moved_m3": 3.25,
        "mean_error_m": None,
        "mean_error_map_m": 0.125,
        "machine_hours": {"dig": 0.5, "total": 0.75},
        "driving_m": 8.0,
        "lost_m3": 0.0625,
        "cycles_run": 5,
    }


@pytest.mark.parametrize("mission", [MISSION, None])
def test_progress_reads_back_from_its_message(mission):
    progress = WorkerProgress(3, active=False, done=True, mission=mission)
    back = WorkerProgress.from_dict(json.loads(progress_msg(progress, cycles_run=5)["data"]))
    assert back.mission is None or np.isnan(back.mission.mean_error_m)  # null read as NaN
    # NaN != NaN: compare the texts, where NaN is spelled alike
    assert json.dumps(back.as_dict()) == json.dumps(progress.as_dict())


def test_a_machine_without_a_design_reports_no_mission():
    assert SimExcavator().progress() == WorkerProgress(None, active=False, done=False)


def test_unknown_ground_is_filled_from_desired_then_nearest():
    ground = ElevationMap(FRAME, np.array([[1, np.nan, 1, 1], [1, 1, 1, np.nan], [1, 1, 1, 1]]))
    desired = ElevationMap(FRAME, np.where(np.arange(12).reshape(3, 4) == 7, np.nan, 5.0))
    filled = filled_ground(ground, desired).z_m
    assert filled[0, 1] == 5.0  # from the desired map
    assert filled[1, 3] == 1.0  # neither knows it: the nearest known cell
    assert not np.isnan(filled).any()


def test_a_design_without_part_or_ground_is_refused():
    machine = SimExcavator()
    desired = ElevationMap.filled(FRAME, 1.0)
    with pytest.raises(WorkerError, match="part"):
        machine.set_design(desired, None, [[0.0, 0.0], [1.0, 0.0]])
    with pytest.raises(WorkerError, match="ground"):
        machine.set_design(desired, np.ones(FRAME.shape), [[0.0, 0.0], [1.0, 0.0]])


def test_only_cycles_that_move_soil_count_as_changes():
    assert soil_changed(SimpleNamespace(dug_bank_m3=0.2, placed_m3=0.0))
    assert not soil_changed(SimpleNamespace(dug_bank_m3=0.0, placed_m3=0.0))
    assert not soil_changed(None)


class _ScanningMachine:
    """A machine whose cycles are given: each moves soil (True) or only scans (False), and
    every one of them learns the height of one more cell of its map."""

    def __init__(self, cycles: list[bool]):
        self.cycles, self.done = list(cycles), 0
        self.z = np.full(FRAME.shape, np.nan)

    @property
    def active(self) -> bool:
        return self.done < len(self.cycles)

    def step(self):
        moved = self.cycles[self.done]
        self.z.flat[self.done] = 1.0 + self.done
        self.done += 1
        return SimpleNamespace(dug_bank_m3=0.5 if moved else 0.0, placed_m3=0.0)

    def observed_map(self) -> ElevationMap:
        return ElevationMap(FRAME, self.z)

    def progress(self) -> WorkerProgress:
        return WorkerProgress(1, active=self.active, done=not self.active)

    def pose(self):
        return None


class _Client:
    """The RosClient calls a worker makes, recorded: the maps it published, by topic."""

    ros_version = 1

    def __init__(self):
        self.maps: list[tuple[str, ElevationMap]] = []

    def publish_map(self, topic, layers, **how) -> bool:
        self.maps.append((topic, layers["elevation"]))
        return True

    def publish(self, topic, type_, msg, **how) -> bool:
        return True


def test_a_scan_changes_the_map_though_no_soil_moved():
    machine = _ScanningMachine([False])
    assert dig_once(machine, cycles=0, max_cycles=0) == (True, True)  # a cell more is known
    assert dig_once(machine, cycles=1, max_cycles=0) == (False, False)  # done: no cycle
    still = _ScanningMachine([False])
    still.step = lambda: SimpleNamespace(dug_bank_m3=0.0, placed_m3=0.0)  # sees nothing new
    assert dig_once(still, cycles=0, max_cycles=1) == (True, False)


@pytest.mark.parametrize("max_cycles", [2, 0])  # the cycle limit, or the mission's end
def test_the_ros_worker_sends_the_map_of_a_final_scan_only_cycle(max_cycles):
    client, machine = _Client(), _ScanningMachine([True, False])
    worker = RosWorker(client, machine, publish_hz=1e-3, max_cycles=max_cycles)
    stop = threading.Event()
    if max_cycles == 0:  # no limit: the worker runs until the machine is done, then idles
        threading.Timer(0.5, stop.set).start()
    assert worker.run(stop) == 0
    sent = [m for topic, m in client.maps if topic == "/excavator/elevation_map"]
    assert len(sent) == 2  # after the first cycle (due at once) and after the last
    assert sent[-1].equals(machine.observed_map())
    assert np.count_nonzero(~np.isnan(sent[-1].z_m)) == 2
