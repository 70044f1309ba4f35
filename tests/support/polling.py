"""Waiting for something that happens in another thread or process."""

from __future__ import annotations

import time


def wait_until(predicate, *, deadline_s: float = 10.0, poll_s: float = 0.05) -> bool:
    """Poll predicate until it holds or the deadline passes; returns its last value."""
    end = time.monotonic() + deadline_s
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(poll_s)
    return bool(predicate())
