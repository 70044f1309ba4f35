"""Commands started before their tests, so that a long one runs beside the others.

A module fixture starts the command (its stdout and stderr go to files), the test that
checks it waits for it to end and reads what it printed. A demo waits on its own relay,
service and worker much of the time, and an experiment in a container leaves the tests
that only start containers a core: run beside them, neither adds its whole time.
"""

from __future__ import annotations

import signal
import subprocess
from dataclasses import dataclass
from pathlib import Path


@dataclass
class Ahead:
    """A started command: its process and the files of its output."""

    proc: subprocess.Popen
    printed: Path
    errors: Path

    def finished(self, timeout_s: float = 600) -> str:
        """What the command printed, once it exited 0."""
        code = self.proc.wait(timeout=timeout_s)
        assert code == 0, f"exited {code}: {self.errors.read_text()[-3000:]}"
        return self.printed.read_text()

    def stop(self) -> None:
        """End it if it still runs (its test failed or did not run): Ctrl-C, then kill."""
        if self.proc.poll() is not None:
            return
        self.proc.send_signal(signal.SIGINT)
        try:
            self.proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(timeout=30)


def start_ahead(
    argv: list[str], *, log_dir: Path, name: str, cwd: Path | None = None, env=None
) -> Ahead:
    """Start argv in cwd; its output goes to log_dir/<name>.out and .err."""
    printed, errors = log_dir / f"{name}.out", log_dir / f"{name}.err"
    with open(printed, "wb") as stdout, open(errors, "wb") as stderr:
        proc = subprocess.Popen(
            argv, cwd=cwd, env=env, stdout=stdout, stderr=stderr, stdin=subprocess.DEVNULL
        )
    return Ahead(proc, printed, errors)
