"""What each machine sent that was refused, and how many of its poses are stored a second.

One ``MachineInputs`` per app (``Context.machine_input``) holds, per machine, the
``RefusalTally`` its ROS link records into (bridge/checks.py) and a ``PoseGate``: a token
bucket of ``machine_pose_hz`` poses a second (a second's worth at once) through which every
pose goes, over ROS or ``POST .../poses``. A pose over the rate is held, not stored: the next
one replaces it (the replaced one is dropped and counted as ``pose_rate``) and the one held
last is stored as soon as the bucket allows, so the machine's newest position always lands.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Generic, Protocol, TypeVar

from embank.bridge.checks import Reason, Refusals, RefusalTally
from embank.bridge.errors import InputRefused

if TYPE_CHECKING:
    from prometheus_client import Counter

log = logging.getLogger("embank.service.ros.machine_input")
P = TypeVar("P")
R = TypeVar("R")
DEFAULT_POSE_HZ = 10.0


class Timer(Protocol):
    def cancel(self) -> None: ...


def daemon_timer(delay_s: float, call: Callable[[], None]) -> Timer:
    """call() in delay_s on a daemon thread of its own."""
    timer = threading.Timer(delay_s, call)
    timer.daemon = True
    timer.start()
    return timer


class PoseGate(Generic[P]):
    """A token bucket of ``rate_hz`` poses a second, ``rate_hz`` (at least 1) at once.

    ``offer(pose, store)`` stores the pose at once (``store(pose)``'s answer) when the bucket
    has a token; otherwise it holds it (None) and a timer stores the held pose, the newest
    offered, once a token is due. ``dropped(reason)`` is told of each pose replaced unstored.
    """

    def __init__(
        self,
        rate_hz: float,
        *,
        dropped: Callable[[Reason, str], object] = lambda reason, detail: None,
        clock: Callable[[], float] = time.monotonic,
        start_timer: Callable[[float, Callable[[], None]], Timer] = daemon_timer,
    ) -> None:
        if not rate_hz > 0:
            raise ValueError(f"rate_hz must be > 0, got {rate_hz!r}")
        self.rate_hz = float(rate_hz)
        self.burst = max(1.0, self.rate_hz)
        self.dropped = dropped
        self.clock = clock
        self.start_timer = start_timer
        self._lock = threading.RLock()
        self._tokens = self.burst
        self._at = clock()
        self._held: tuple[P, Callable[[P], object]] | None = None
        self._timer: Timer | None = None

    def _refill(self) -> None:
        now = self.clock()
        self._tokens = min(self.burst, self._tokens + (now - self._at) * self.rate_hz)
        self._at = now

    def wait_s(self) -> float:
        """How long until the next token [s] (0 when one is there)."""
        with self._lock:
            self._refill()
            return self._wait_s()

    def _wait_s(self) -> float:
        return max(0.0, (1.0 - self._tokens) / self.rate_hz)

    def offer(self, pose: P, store: Callable[[P], R]) -> R | None:
        with self._lock:
            self._refill()
            if self._held is None and self._tokens >= 1.0:
                self._tokens -= 1.0
                return store(pose)
            if self._held is not None:
                self.dropped(
                    "pose_rate",
                    f"a pose was replaced by a newer one unstored: at most {self.rate_hz:g} "
                    f"poses a second are stored (machine_pose_hz), the newest kept",
                )
            self._held = (pose, store)
            if self._timer is None:
                self._timer = self.start_timer(self._wait_s(), self._flush)
            return None

    def _flush(self) -> None:
        """Store the held pose when its token is due; else wait for it again."""
        with self._lock:
            self._timer = None
            if self._held is None:
                return
            self._refill()
            if self._tokens < 1.0:
                self._timer = self.start_timer(self._wait_s(), self._flush)
                return
            (pose, store), self._held = self._held, None
            self._tokens -= 1.0
            try:
                store(pose)
            except InputRefused as exc:
                self.dropped(exc.reason, str(exc))  # type: ignore[arg-type]
            except Exception:  # the held pose is lost, never the gate
                log.exception("storing a held pose failed")

    def cancel(self) -> None:
        with self._lock:
            if self._timer is not None:
                self._timer.cancel()
            self._timer, self._held = None, None


class MachineInputs:
    """Per machine (by id, or a site link's name): its refusal tally and pose gate.

    ``counter``: the /metrics counter of refusals, labelled by site and reason.
    """

    def __init__(self, counter: Counter | None = None, *, pose_hz: float = DEFAULT_POSE_HZ):
        self.counter = counter
        self.pose_hz = pose_hz
        self._lock = threading.Lock()
        self._tallies: dict[int | str, RefusalTally] = {}
        self._gates: dict[int, PoseGate] = {}

    def tally(self, key: int | str, site: str) -> RefusalTally:
        """The tally of machine key (created at the first use) on site."""
        with self._lock:
            tally = self._tallies.get(key)
            if tally is None:
                tally = self._tallies[key] = RefusalTally(self._listeners(site))
            return tally

    def refusals(self, key: int | str) -> Refusals:
        """What machine key had refused so far (nothing for a machine never heard of)."""
        with self._lock:
            tally = self._tallies.get(key)
        return Refusals() if tally is None else tally.snapshot()

    def _listeners(self, site: str) -> tuple[Callable[[Reason], None], ...]:
        counter = self.counter
        if counter is None:
            return ()
        return (lambda reason: counter.labels(site=site, reason=reason).inc(),)

    def gate(self, machine_id: int, site: str) -> PoseGate:
        """The pose gate of machine machine_id; what it drops goes to the machine's tally."""
        tally = self.tally(machine_id, site)
        with self._lock:
            gate = self._gates.get(machine_id)
            if gate is None:
                gate = self._gates[machine_id] = PoseGate(
                    self.pose_hz,
                    dropped=lambda reason, detail: tally.add(InputRefused(reason, detail)),
                )
            return gate

    def stop(self) -> None:
        with self._lock:
            gates = list(self._gates.values())
        for gate in gates:
            gate.cancel()
