"""Revision computes in child processes (service.compute.processes): real spawned processes."""

from __future__ import annotations

import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import svc_standin_engine as standin
from svc_helpers import ENGINE, PAD, process_alive, ramp_map
from test_checks_route import COLS, RES_M, ROWS, SPEC, plane_m

from embank.design.errors import DesignError
from embank.service.compute.processes import ComputeCrashed, ProcessComputeEngine, _best_child
from embank.service.pipeline.engine import ComputeStopped, load_engine
from embank.service.pipeline.revision_work import revision_work, work_here
from embank.terrain.elevation_map import ElevationMap
from embank.terrain.frame import MapFrame
from tests.support.polling import wait_until

REAL_ENGINE = "embank.service.pipeline.engine:DesignPackageEngine"


@pytest.fixture(scope="module")
def engine():
    """Two compute children, shared by the tests that neither kill nor stop them."""
    engine = ProcessComputeEngine(ENGINE, processes=2)
    yield engine
    engine.close()


@pytest.fixture
def killable_engine(monkeypatch):
    """Two compute children of a test alone, which the stand-in's killer height kills."""
    monkeypatch.setenv(standin.KILL_ENV, "1")  # the children (spawned now) may be killed
    engine = ProcessComputeEngine(ENGINE, processes=2)
    yield engine
    engine.close()


def test_a_compute_in_a_child_equals_the_compute_here_bit_for_bit(engine):
    original, current = ramp_map(), ramp_map(offset_m=0.25)
    spec = {"pad": PAD, "swell_factor": 1.05}
    here = load_engine(ENGINE).compute(spec, original, current)
    there = engine.compute(spec, original, current)
    assert np.array_equal(there.desired.z_m, here.desired.z_m)
    assert np.array_equal(there.part, here.part)
    assert there.volumes == here.volumes
    assert (there.free_value, there.imbalance_m3) == (here.free_value, here.imbalance_m3)


def test_a_revisions_work_in_a_child_is_the_work_here_bit_for_bit():
    """The real engine: compute, packed stored form and progress in one call."""
    frame = MapFrame(origin_x_m=0.0, origin_y_m=0.0, resolution_m=RES_M, rows=ROWS, cols=COLS)
    original = ElevationMap(frame, plane_m().astype(np.float32))
    current = ElevationMap(frame, plane_m(offset_m=-0.01).astype(np.float32))
    here = work_here(load_engine(REAL_ENGINE), SPEC, original, current)
    engine = ProcessComputeEngine(REAL_ENGINE, processes=1)
    try:
        there = revision_work(engine, SPEC, original, current)
    finally:
        engine.close()
    assert there.desired_packed == here.desired_packed  # blob and sha256 of the float32 map
    assert there.part_packed == here.part_packed
    assert there.progress == here.progress
    assert there.result.free_value == here.result.free_value


SPEC_PAD = {"pad": PAD, "swell_factor": 1.05}


def _ramp_compute_here():
    return load_engine(ENGINE).compute(SPEC_PAD, ramp_map(), ramp_map(offset_m=0.25))


def _ramp_compute_in_one_child():
    """(the result, the child's outbox path, whether the server's ends of the transport are
    open) of the ramp compute in a one-child engine, as left by the call."""
    engine = ProcessComputeEngine(ENGINE, processes=1)
    try:
        there = engine.compute(SPEC_PAD, ramp_map(), ramp_map(offset_m=0.25))
        child = engine._idle[0]
        return there, child._hello.result()[1], (child._outbox, child._inbox) != (None, None)
    finally:
        engine.close()


def test_the_maps_cross_to_the_child_and_back_through_shared_memory(engine):
    there = engine.compute(SPEC_PAD, ramp_map(), ramp_map(offset_m=0.25))
    child = engine._idle[-1]  # the one that computed: given back last
    pid, path = child._hello.result()
    assert path.startswith(f"/proc/{pid}/fd/")  # the child's own memfd
    assert child._inbox is not None  # opened on the first call
    assert there.desired.z_m.tobytes() == _ramp_compute_here().desired.z_m.tobytes()


def test_without_shared_memory_the_calls_go_through_the_pipe_with_the_same_result(monkeypatch):
    import embank.service.compute.processes as compute_processes

    monkeypatch.setattr(compute_processes, "open_outbox", lambda name: None)  # as off Linux
    there, child_path, server_ends_open = _ramp_compute_in_one_child()
    assert child_path is None and not server_ends_open
    here = _ramp_compute_here()
    assert there.desired.z_m.tobytes() == here.desired.z_m.tobytes()
    assert there.volumes == here.volumes


def test_a_child_memfd_this_process_cannot_open_leaves_the_calls_to_the_pipe(monkeypatch):
    import embank.service.compute.processes as compute_processes

    def refused(path):
        raise PermissionError(f"{path}: not open to this process")

    monkeypatch.setattr(compute_processes, "Inbox", refused)  # the parent's side only
    there, child_path, server_ends_open = _ramp_compute_in_one_child()
    assert child_path is not None  # the child has its memfd
    assert not server_ends_open  # but the calls use the pipe
    assert there.desired.z_m.tobytes() == _ramp_compute_here().desired.z_m.tobytes()


class _Seen:
    def __init__(self, *keys: str):
        self.keys = dict.fromkeys(keys)


def test_a_compute_goes_to_a_child_that_has_its_spec_else_to_the_least_used():
    idle = [_Seen("a", "b"), _Seen("c"), _Seen("d", "e", "f")]
    assert _best_child(idle, "c") == 1  # warm there, though another has seen fewer
    assert _best_child(idle, "f") == 2
    assert _best_child(idle, "z") == 1  # new: to the child holding the fewest specs
    assert _best_child([_Seen("a"), _Seen()], "z") == 1


def test_a_child_remembers_the_specs_its_cache_holds(engine):
    """Up to the engine's RevisionCache capacity (CACHED_SPECS), the latest kept."""
    from embank.service.pipeline.engine import CACHED_SPECS

    child = engine._idle[0]
    for i in range(CACHED_SPECS + 2):
        child.computed(f"spec-{i}")
    assert list(child.keys) == [f"spec-{i}" for i in range(2, CACHED_SPECS + 2)]
    child.computed("spec-2")  # computed again: now the latest, so spec-3 goes first
    child.computed("new")
    assert list(child.keys) == [f"spec-{i}" for i in range(4, CACHED_SPECS + 2)] + [
        "spec-2",
        "new",
    ]


def test_a_domain_error_of_the_child_arrives_as_itself(engine):
    far = {"min_x_m": 500.0, "min_y_m": 500.0, "max_x_m": 501.0, "max_y_m": 501.0}
    with pytest.raises(DesignError, match="pad covers no known cell"):
        engine.compute({"pad": far}, ramp_map(), ramp_map(offset_m=0.1))


def test_a_child_that_dies_is_replaced(killable_engine):
    poison = ramp_map().z_m.copy()
    poison[0, 0] = standin.KILLER_HEIGHT_M
    for _ in range(3):  # more deaths than children: each one was replaced
        with pytest.raises(ComputeCrashed, match="died"):
            killable_engine.compute({"pad": PAD}, ramp_map(), ramp_map().with_z(poison))
    result = killable_engine.compute({"pad": PAD}, ramp_map(), ramp_map(offset_m=0.5))
    assert result.balanced


def test_processes_must_be_positive():
    with pytest.raises(ValueError, match="processes must be >= 1, got 0"):
        ProcessComputeEngine(ENGINE, processes=0)


def test_close_ends_a_compute_in_progress_at_once_and_says_the_service_stopped(tmp_path):
    engine = ProcessComputeEngine(ENGINE, processes=1)
    outcome: dict = {}
    computing = tmp_path / "computing"
    spec = {"pad": PAD, "sleep_s": 30.0, "started_file": str(computing)}

    def compute() -> None:
        try:
            engine.compute(spec, ramp_map(), ramp_map(offset_m=0.1))
        except ComputeStopped as exc:
            outcome["stopped"] = str(exc)

    worker = threading.Thread(target=compute)
    worker.start()
    assert wait_until(computing.exists, deadline_s=60)  # the child sleeps in the compute
    started = time.monotonic()
    engine.close()
    worker.join(timeout=10)
    assert not worker.is_alive()
    assert time.monotonic() - started < 5.0  # not the 30 s of the compute
    assert outcome == {"stopped": "the service stopped during the compute"}
    with pytest.raises(ComputeStopped, match="stopped before the compute"):
        engine.compute({"pad": PAD}, ramp_map(), ramp_map())


_PARENT = """
import sys, time
sys.path.insert(0, {here!r})
from embank.service.compute.processes import ProcessComputeEngine
from svc_helpers import ENGINE, PAD, ramp_map
engine = ProcessComputeEngine(ENGINE, processes=2)
engine.compute({{"pad": PAD}}, ramp_map(), ramp_map(offset_m=0.1))
import multiprocessing
print(" ".join(str(p.pid) for p in multiprocessing.active_children()), flush=True)
time.sleep(600)
"""


def test_the_children_of_a_killed_server_exit_with_it(tmp_path):
    here = str(Path(__file__).parent)
    parent = subprocess.Popen(
        [sys.executable, "-c", _PARENT.format(here=here)], stdout=subprocess.PIPE, text=True
    )
    try:
        pids = [int(p) for p in parent.stdout.readline().split()]
    finally:
        parent.kill()
        parent.wait()
    assert len(pids) >= 2  # the two compute children (and the resource tracker, if any)
    alive = lambda: [pid for pid in pids if process_alive(pid)]  # noqa: E731
    assert wait_until(lambda: not alive(), deadline_s=10.0), alive()
