"""`embank demo --small`: the whole loop in real processes, its table, its pictures, its cleanup."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from embank.cli import main

PNG = b"\x89PNG\r\n\x1a\n"
PICTURES = (
    "survey.png",
    "design-cutfill.png",
    "final-cutfill.png",
    "final-section.png",
    "final-error.png",
    "built.png",
)


def child_pids(printed: str) -> list[int]:
    """The pids the demo reports for the processes it started."""
    return [int(pid) for pid in re.findall(r"\(pid (\d+)", printed)]


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    state = (
        Path(f"/proc/{pid}/stat").read_text().split()[2]
        if Path(f"/proc/{pid}/stat").exists()
        else "X"
    )
    return state not in ("Z", "X")  # a zombie has exited


def table_value(printed: str, label: str) -> float:
    """The final-revision column of the table row that starts with ``label``."""
    for line in printed.splitlines():
        if line.startswith(label):
            return float(line[len(label) :].split()[0])
    raise AssertionError(f"no row {label!r} in:\n{printed}")


def demo(out: Path, *extra: str, **popen) -> subprocess.Popen:
    argv = [sys.executable, "-m", "embank", "demo", "--small", "--out", str(out), *extra]
    return subprocess.Popen(
        argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, **popen
    )


@pytest.mark.slow
def test_small_demo_builds_the_embankment_prints_the_table_and_stops_everything(tmp_path):
    out = tmp_path / "demo-out"
    proc = demo(out)
    printed, _ = proc.communicate(timeout=280)
    assert proc.returncode == 0, printed
    for row in (
        "cut (bank) [m3]",
        "fill (placed) [m3]",
        "mean |error| overall [m]",
        "  simulator's true ground, parts in reach incl. crest [m]",
        "  swale [m]",
        "  front face [m]",
        "  crest [m] (dumped; worked where in reach)",
        "  back face [m] (dumped, out of reach)",
        "  first half of the line [m]",
        "dig cycles",
        "machine hours",
    ):
        assert row in printed
    # overall is the mean over the worked parts only (swale and front face, as `embank
    # simulate`): a cell-weighted mean of the two, so it lies between them
    overall = table_value(printed, "mean |error| overall [m]")
    worked = [table_value(printed, f"  {part} [m]") for part in ("swale", "front face")]
    assert min(worked) <= overall <= max(worked)
    assert "crest and back face: placed by dumping." in printed
    # the machine's poses came over ROS and were stored: the site page draws this track
    track = re.search(
        r"track    heap1: (\d+) poses over ROS, last at x ([\d.]+) m, y ([\d.]+) m", printed
    )
    assert track is not None, printed
    assert int(track[1]) >= 2 and 0 < float(track[2]) < 36 and 0 < float(track[3]) < 30
    for name in PICTURES:
        assert f"picture  {out / name}" in printed
        assert (out / name).read_bytes()[:8] == PNG
    assert (out / "survey.laz").stat().st_size > 0
    assert "stopped relay, service, worker" in printed
    pids = child_pids(printed)
    assert len(pids) == 3 and not any(alive(pid) for pid in pids)


@pytest.mark.slow
def test_ctrl_c_stops_every_process_the_demo_started(tmp_path):
    out = tmp_path / "demo-out"
    proc = demo(out)
    lines = []
    for line in proc.stdout:  # interrupt once the relay and the service run
        lines.append(line)
        if line.startswith("service"):
            break
    pids = child_pids("".join(lines))
    assert len(pids) == 2 and all(alive(pid) for pid in pids), "".join(lines)
    proc.send_signal(signal.SIGINT)
    rest, _ = proc.communicate(timeout=60)
    assert proc.returncode == 130, "".join(lines) + rest
    assert "stopped relay, service" in rest
    assert not any(alive(pid) for pid in pids)


@pytest.mark.slow
def test_a_loop_that_does_not_settle_in_time_exits_1_and_still_stops_everything(tmp_path):
    out = tmp_path / "demo-out"
    proc = demo(out, "--timeout", "1")
    printed, _ = proc.communicate(timeout=120)
    assert proc.returncode == 1, printed
    assert "did not settle within the time limit" in printed
    assert "mean |error| overall [m]" in printed  # the table of what was reached
    pids = child_pids(printed)
    assert len(pids) == 3 and not any(alive(pid) for pid in pids)


def test_demo_refuses_a_bad_resolution_before_starting_anything(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path / "d"), "--resolution", "5"]) == 2
    assert "--resolution" in capsys.readouterr().err
    assert not (tmp_path / "d").exists()
