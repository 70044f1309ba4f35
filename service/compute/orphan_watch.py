"""A child process that ends itself once its server is gone.

A child the server spawned (a compute process, a decode worker) waits on pipes whose other
ends it may hold itself, so a SIGKILLed server does not always wake it: it is reparented and
would wait forever. ``watch_parent`` starts a daemon thread that looks every ``period_s``
whether the process has been reparented (or ``expired()`` says its work ran too long) and
then ends the process at once with ``exit_code``.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable


def watch_parent(
    period_s: float, *, exit_code: int, expired: Callable[[], bool] = lambda: False
) -> None:
    """Start the watch of this process's parent (the module docstring)."""
    parent_pid = os.getppid()

    def watch() -> None:
        while True:
            time.sleep(period_s)
            if os.getppid() != parent_pid or expired():
                os._exit(exit_code)

    threading.Thread(target=watch, name="embank-orphan-watch", daemon=True).start()
