"""Revision computes in child processes (service.compute_processes): real spawned processes."""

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

from embank.design.errors import DesignError
from embank.service.compute_processes import ComputeCrashed, ProcessComputeEngine
from embank.service.engine import ComputeStopped, load_engine


@pytest.fixture
def engine(monkeypatch):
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


def test_a_domain_error_of_the_child_arrives_as_itself(engine):
    far = {"min_x_m": 500.0, "min_y_m": 500.0, "max_x_m": 501.0, "max_y_m": 501.0}
    with pytest.raises(DesignError, match="pad covers no known cell"):
        engine.compute({"pad": far}, ramp_map(), ramp_map(offset_m=0.1))


def test_a_child_that_dies_is_replaced(engine):
    poison = ramp_map().z_m.copy()
    poison[0, 0] = standin.KILLER_HEIGHT_M
    for _ in range(3):  # more deaths than children: each one was replaced
        with pytest.raises(ComputeCrashed, match="died"):
            engine.compute({"pad": PAD}, ramp_map(), ramp_map().with_z(poison))
    result = engine.compute({"pad": PAD}, ramp_map(), ramp_map(offset_m=0.5))
    assert result.balanced


def test_processes_must_be_positive():
    with pytest.raises(ValueError, match="processes must be >= 1, got 0"):
        ProcessComputeEngine(ENGINE, processes=0)


def test_close_ends_a_compute_in_progress_at_once_and_says_the_service_stopped():
    engine = ProcessComputeEngine(ENGINE, processes=1)
    outcome: dict = {}

    def compute() -> None:
        try:
            engine.compute({"pad": PAD, "sleep_s": 30.0}, ramp_map(), ramp_map(offset_m=0.1))
        except ComputeStopped as exc:
            outcome["stopped"] = str(exc)

    worker = threading.Thread(target=compute)
    worker.start()
    time.sleep(2.0)  # the child has started and sleeps in the compute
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
from embank.service.compute_processes import ProcessComputeEngine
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
    deadline = time.monotonic() + 10.0
    alive = pids
    while alive and time.monotonic() < deadline:
        time.sleep(0.2)
        alive = [pid for pid in pids if process_alive(pid)]
    assert alive == []
