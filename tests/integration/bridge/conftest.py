"""Fixtures: a relay per module on a free port, and roslibpy clients closed after each test.

roslibpy's Twisted reactor runs in a daemon thread and can be started only once per process,
so every client of every test shares it; each test opens its own Ros connections.
"""

from __future__ import annotations

import functools

import pytest

from embank.bridge.relay import RelayThread
from tests.support import polling

# the tests here poll a local relay: every 20 ms rather than the shared helper's 50 ms
wait_until = functools.partial(polling.wait_until, poll_s=0.02)


@pytest.fixture(scope="session")
def small_design():
    """A 3 m straight embankment on a gently sloping 0.1 m site (about 50 dig cycles)."""
    from embank.fabrication import scenarios

    line = scenarios.line_from_curvature((2.0, 3.0), 0.0, [(3.0, 0.0)], step_m=0.25)
    frame = scenarios.frame_around(line, margin_m=5.0, resolution_m=0.1)
    original = scenarios.sloping_site(frame, slope_x=0.01, slope_y=0.0, z0_m=400.0)
    design = scenarios.build_design(original, line, scenarios.Section())  # unbalanced is fine
    return original, design


@pytest.fixture(scope="module")
def relay():
    server = RelayThread().start()
    yield server
    server.stop()


@pytest.fixture
def connect():
    """connect(port) -> a connected roslibpy.Ros; all are closed at the end of the test."""
    import roslibpy

    opened = []

    def _connect(port: int, *, wait: bool = True):
        ros = roslibpy.Ros("127.0.0.1", port)
        opened.append(ros)
        if wait:
            ros.run(10)
        else:
            ros.factory.manager.run()
        return ros

    yield _connect
    for ros in opened:
        if ros.is_connected:
            ros.close()
