"""A machine's pose gate: a second's worth of poses at once, then the newest held, never more."""

from __future__ import annotations

import pytest

from embank.bridge.errors import InputRefused
from embank.service.ros.machine_input import MachineInputs, PoseGate


class Clock:
    def __init__(self) -> None:
        self.now_s = 100.0

    def __call__(self) -> float:
        return self.now_s


class Timers:
    """start_timer that records (delay, call) and runs nothing by itself."""

    def __init__(self) -> None:
        self.pending: list[tuple[float, object]] = []

    def __call__(self, delay_s, call):
        self.pending.append((delay_s, call))
        return self

    def cancel(self) -> None:
        self.pending.clear()

    def fire(self) -> None:
        (_, call), *self.pending = self.pending
        call()


def _gate(rate_hz=2.0):
    clock, timers, dropped, stored = Clock(), Timers(), [], []
    gate = PoseGate(
        rate_hz, dropped=lambda r, d: dropped.append(r), clock=clock, start_timer=timers
    )
    return gate, clock, timers, dropped, stored


def test_a_burst_stores_a_seconds_worth_then_holds_the_newest_and_drops_the_rest():
    gate, clock, timers, dropped, stored = _gate(2.0)
    answers = [gate.offer(k, lambda p: stored.append(p) or f"stored {p}") for k in range(6)]
    assert answers == ["stored 0", "stored 1", None, None, None, None]
    assert stored == [0, 1] and dropped == ["pose_rate"] * 3  # 2, 3, 4 replaced unstored
    assert [d for d, _ in timers.pending] == [pytest.approx(0.5)]  # one timer, 1 / rate_hz
    clock.now_s += 0.5
    timers.fire()
    assert stored == [0, 1, 5] and timers.pending == []


def test_a_held_pose_waits_for_its_token_when_the_timer_comes_early():
    gate, clock, timers, dropped, stored = _gate(1.0)
    gate.offer("a", stored.append)
    gate.offer("b", stored.append)
    clock.now_s += 0.4
    timers.fire()  # 0.6 s of the token still to come: the timer is started again
    assert stored == ["a"] and [d for d, _ in timers.pending] == [pytest.approx(0.6)]
    clock.now_s += 0.6
    timers.fire()
    assert stored == ["a", "b"] and dropped == []


def test_poses_at_the_rate_are_all_stored_at_once():
    gate, clock, timers, dropped, stored = _gate(10.0)
    for k in range(50):
        clock.now_s += 0.1
        assert gate.offer(k, lambda p: stored.append(p) or p) == k
    assert stored == list(range(50)) and dropped == [] and timers.pending == []


def test_a_held_pose_the_service_refuses_is_counted_with_its_reason():
    gate, clock, timers, dropped, _ = _gate(1.0)

    def refuse(pose):
        raise InputRefused("off_site", "off the site")

    gate.offer("a", lambda p: None)
    gate.offer("b", refuse)
    clock.now_s += 1.0
    timers.fire()
    assert dropped == ["off_site"]


def test_a_machines_gate_tells_its_tally():
    inputs = MachineInputs(pose_hz=1.0)
    gate = inputs.gate(7, "dyke")
    for k in range(4):
        gate.offer(k, lambda p: None)
    inputs.stop()
    snap = inputs.refusals(7)
    assert dict(snap.counts) == {"pose_rate": 2} and snap.last.reason == "pose_rate"
    assert "at most 1 poses a second" in snap.last.detail
    assert dict(inputs.refusals(8).counts) == {}
