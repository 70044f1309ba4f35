"""Where the suite's CPU goes: a pytest plugin that sums CPU seconds by test file.

Enabled with ``EMBANK_TEST_CPU_REPORT=path`` (tests/conftest.py loads the plugin). Each test's
setup, call and teardown is charged the CPU of the pytest worker and of the processes it
reaped meanwhile (RUSAGE_CHILDREN: a served process counts where its fixture stops it, so
per file the figures add up; a grandchild its parent never waits for is not seen). Each
xdist worker appends one JSON line per file to the path; ``python -m tests.support.cpu_report
path`` prints the table, most expensive first, with the wall seconds beside.
"""

from __future__ import annotations

import json
import os
import resource
import sys
import time
from collections import defaultdict
from pathlib import Path

import pytest

ENV = "EMBANK_TEST_CPU_REPORT"


def _cpu_s() -> float:
    own = resource.getrusage(resource.RUSAGE_SELF)
    reaped = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + reaped.ru_utime + reaped.ru_stime


class CpuByFile:
    def __init__(self, path: Path):
        self.path = path
        self.cpu_s: dict[str, float] = defaultdict(float)
        self.wall_s: dict[str, float] = defaultdict(float)

    @pytest.hookimpl(hookwrapper=True)
    def pytest_runtest_protocol(self, item, nextitem):
        cpu, wall = _cpu_s(), time.monotonic()
        yield
        name = item.nodeid.split("::")[0]
        self.cpu_s[name] += _cpu_s() - cpu
        self.wall_s[name] += time.monotonic() - wall

    def pytest_sessionfinish(self, session):
        with open(self.path, "a") as out:
            for name, cpu_s in self.cpu_s.items():
                out.write(json.dumps({"file": name, "cpu_s": cpu_s, "wall_s": self.wall_s[name]}))
                out.write("\n")


def pytest_configure(config):
    path = os.environ.get(ENV)
    if path:
        config.pluginmanager.register(CpuByFile(Path(path)), "embank-cpu-by-file")


def table(path: Path, top: int = 60) -> str:
    cpu_s: dict[str, float] = defaultdict(float)
    wall_s: dict[str, float] = defaultdict(float)
    for line in path.read_text().splitlines():
        row = json.loads(line)
        cpu_s[row["file"]] += row["cpu_s"]
        wall_s[row["file"]] += row["wall_s"]
    lines = [
        f"{'cpu s':>8} {'wall s':>8}  file",
        f"{sum(cpu_s.values()):8.1f} {sum(wall_s.values()):8.1f}  (all {len(cpu_s)} files)",
    ]
    for name in sorted(cpu_s, key=cpu_s.get, reverse=True)[:top]:  # type: ignore[arg-type]
        lines.append(f"{cpu_s[name]:8.1f} {wall_s[name]:8.1f}  {name}")
    return "\n".join(lines)


if __name__ == "__main__":
    print(table(Path(sys.argv[1]), *(int(a) for a in sys.argv[2:3])))
