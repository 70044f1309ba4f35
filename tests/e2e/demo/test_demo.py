"""`embank demo --small`: the whole loop in real processes, its table, its pictures, its cleanup,
and what it built: the error bound and the cut/fill balance, recomputed from its maps.

The whole run is made once, on the georeferenced site (``--site lv95``: the S-curve moved to
CH1903+ / LV95, EPSG:2056; the machine works in local coordinates, everything stored is in
LV95 metres), and its database is served again once; the tests read both. The demo on the
local site, as `make demo` runs it, is run whole by the installed and the container tests
(tests/e2e/house).
"""

from __future__ import annotations

import io
import json
import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import httpx
import numpy as np
import pytest

from embank.cli import main
from embank.design.balance import ABS_TOL_M3, REL_TOL
from embank.examples import example_path
from embank.processes import start_service, stop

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


def table_value(printed: str, label: str, column: int = -1) -> float:
    """A column of the table row that starts with ``label``: by default the final revision's
    (the first figure of a row that has only final and paper figures), or ``column`` 0 or 1
    of a row with a revision 1 figure (0: revision 1, 1: final)."""
    for line in printed.splitlines():
        if line.startswith(label):
            figures = line[len(label) :].split()
            return float(figures[0] if column == -1 else figures[column])
    raise AssertionError(f"no row {label!r} in:\n{printed}")


# the paper's S-curve (FACTS.md, Sect. 4.1): mean error per cell overall and on the concave
# first part, the figures the demo's table sets its own beside
PAPER_ERROR_M, PAPER_FIRST_PART_ERROR_M = 0.056, 0.038
SWELL = json.loads(example_path("s-curve.json").read_text())["soil"]["swell_factor"]
WORKED = (1, 2)  # the part labels of the swale and the front face (terrain/parts.py)


def geotiff_m(data: bytes) -> tuple[np.ndarray, float]:
    """(heights [m] float64 with row 0 the southernmost, as the maps' rows run; cell size [m])
    of a north-up GeoTIFF, by rasterio."""
    from rasterio.io import MemoryFile

    with MemoryFile(data) as memory, memory.open() as src:
        assert src.transform.a == -src.transform.e  # square cells, north up
        return src.read(1)[::-1].astype(np.float64), src.transform.a


def cut_fill_m3(original, desired, cell_m) -> tuple[float, float]:
    """Bank cut and placed fill of desired against original over the cells both know."""
    known = np.isfinite(original) & np.isfinite(desired)
    dz = (desired - original)[known]
    return -dz[dz < 0].sum() * cell_m**2, dz[dz > 0].sum() * cell_m**2


def soil_budget_m3(original, current, desired, part, cell_m) -> tuple[float, float]:
    """(needed, available) placed volume as design/balance.py states it: on the footprint
    max(D - Tc, 0) needed, max(Tc - max(D, T0), 0) + swell max(min(Tc, T0) - D, 0) available;
    off it the net Tc - T0 available; Tc unknown is T0."""
    known = np.isfinite(original) & np.isfinite(desired)
    now = np.where(np.isfinite(current), current, original)
    on, off = known & (part != 0), known & (part == 0)
    needed = np.maximum(desired - now, 0.0)[on].sum()
    loose = np.maximum(now - np.maximum(desired, original), 0.0)
    bank = SWELL * np.maximum(np.minimum(now, original) - desired, 0.0)
    available = (loose + bank)[on].sum() + (now - original)[off].sum()
    return needed * cell_m**2, available * cell_m**2


def mean_normal_error_m(built, desired, part, cell_m) -> float:
    """Mean |built - desired| along the desired surface's normal, e = dz / sqrt(1 + zx^2 + zy^2)
    (FACTS.md), over the worked parts' cells both maps know; a gradient next to an unknown
    cell counts as flat."""
    zy, zx = (np.nan_to_num(g) for g in np.gradient(desired, cell_m))
    error = (built - desired) / np.sqrt(1.0 + zx**2 + zy**2)
    cells = np.isin(part, WORKED) & np.isfinite(error)
    return float(np.abs(error[cells]).mean())


class StoppedDemo:
    """The demo's database served again (no ROS link) to read its revisions and maps."""

    def __init__(self, out: Path, log_dir: Path, site: str):
        log_dir.mkdir(parents=True, exist_ok=True)
        self.child, self.url = start_service(f"sqlite:///{out / 'embank.db'}", log_dir=log_dir)
        self.http = httpx.Client(base_url=f"{self.url}/v1/sites/{site}", timeout=60)

    def close(self) -> None:
        self.http.close()
        stop(self.child)

    def revisions(self) -> list[dict]:
        return self.http.get("/designs/1/revisions").raise_for_status().json()

    def survey_m(self, survey_id: int) -> np.ndarray:
        params = {"format": "tif"}
        return geotiff_m(self.http.get(f"/surveys/{survey_id}/map", params=params).content)[0]

    def desired_m(self, number: int) -> np.ndarray:
        path = f"/designs/1/revisions/{number}/desired"
        return geotiff_m(self.http.get(path, params={"format": "tif"}).content)[0]

    def part(self, number: int) -> np.ndarray:
        path = f"/designs/1/revisions/{number}/parts"
        return np.load(io.BytesIO(self.http.get(path, params={"format": "npy"}).content))

    def latest_survey_id(self) -> int:
        return self.http.get("/surveys").raise_for_status().json()[-1]["id"]


def demo(out: Path, *extra: str, **popen) -> subprocess.Popen:
    argv = [sys.executable, "-m", "embank", "demo", "--small", "--out", str(out), *extra]
    return subprocess.Popen(
        argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, **popen
    )


# where the lv95 site's grid begins in EPSG:2056 [m] (embank/cmd_demo.py, SITES)
LV95_ORIGIN = (2683100.0, 1247200.0)
TRACK = r"track    heap1: (\d+) poses over ROS, last at x ([\d.]+) m, y ([\d.]+) m"


@pytest.fixture(scope="module")
def lv95_demo(tmp_path_factory) -> tuple[Path, str]:
    """`embank demo --small --site lv95`, run to its end: (its --out folder, what it printed)."""
    out = tmp_path_factory.mktemp("demo") / "demo-out"
    proc = demo(out, "--site", "lv95")
    printed, _ = proc.communicate(timeout=280)
    assert proc.returncode == 0, printed
    return out, printed


@pytest.fixture(scope="module")
def stopped(lv95_demo, tmp_path_factory):
    """The finished demo's database, served again."""
    served = StoppedDemo(lv95_demo[0], tmp_path_factory.mktemp("reread-logs"), site="lv95")
    yield served
    served.close()


@pytest.mark.slow
def test_small_demo_builds_the_embankment_prints_the_table_and_stops_everything(lv95_demo, stopped):
    out, printed = lv95_demo
    for row in (
        "cut (bank) [m3]",
        "fill (placed) [m3]",
        "mean |error| overall [m]",
        "  simulator's true ground, parts in reach incl. crest [m]",
        "  swale [m]",
        "  front face [m]",
        "  crest [m] (dumped; worked where in reach)",
        "  back face [m] (not built: out of reach)",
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
    assert "back face: out of the arm's reach (paper Sect. 3, Fig. 9)" in " ".join(printed.split())
    # the machine's poses came over ROS and were stored: the site page draws this track
    track = re.search(TRACK, printed)
    assert track is not None, printed
    x0, y0 = LV95_ORIGIN
    assert int(track[1]) >= 2
    assert x0 < float(track[2]) < x0 + 36 and y0 < float(track[3]) < y0 + 30
    for name in PICTURES:
        assert f"picture  {out / name}" in printed
        assert (out / name).read_bytes()[:8] == PNG
    assert (out / "survey.laz").stat().st_size > 0
    assert "stopped relay, service, worker" in printed
    pids = child_pids(printed)
    assert len(pids) == 3 and not any(alive(pid) for pid in pids)
    built_within_the_papers_error_and_balanced(out, printed, stopped)


@pytest.mark.slow
def test_the_small_demo_on_the_lv95_site_stores_lv95_coordinates(lv95_demo, stopped):
    _, printed = lv95_demo
    track = re.search(TRACK, printed)
    assert track is not None, printed
    x0, y0 = LV95_ORIGIN
    frame = httpx.get(stopped.url + "/v1/sites/lv95").raise_for_status().json()["frame"]
    assert (frame["crs"], frame["origin_x_m"], frame["origin_y_m"]) == ("EPSG:2056", x0, y0)
    http = stopped.http
    machine = http.get("/machines").raise_for_status().json()[0]
    assert (machine["frame_id"], machine["coordinates"]) == ("map", "local")
    poses = http.get("/machines/heap1/poses").raise_for_status().json()
    assert len(poses) == int(track[1])
    assert all(x0 - 10 < p["x_m"] < x0 + 46 for p in poses)
    assert all(y0 - 10 < p["y_m"] < y0 + 40 for p in poses)
    sent = http.get("/machines/heap1/surveys").raise_for_status().json()
    assert len(sent) >= 1  # the machine's local maps landed on the LV95 grid


def built_within_the_papers_error_and_balanced(out: Path, printed: str, demo: StoppedDemo) -> None:
    """What the demo built, from its maps: its reported error recomputed and within the paper's,
    and revision 1 and the final revision balanced within the design's tolerance."""
    original, cell_m = geotiff_m((out / "survey.tif").read_bytes())  # what the demo wrote
    revisions = demo.revisions()
    first, final = revisions[0], revisions[-1]
    assert first["number"] == 1 and first["survey_id"] == 1
    np.testing.assert_array_equal(demo.survey_m(1), original)
    # revision 1, on the first survey: placed fill = swell x bank cut (design/balance.py)
    cut, fill = cut_fill_m3(original, demo.desired_m(1), cell_m)
    assert (cut, fill) == pytest.approx(
        (first["volumes"]["cut_m3"], first["volumes"]["fill_m3"]), abs=1e-6
    )
    assert abs(fill - SWELL * cut) <= max(REL_TOL * fill, ABS_TOL_M3)
    for label, value in (("cut (bank) [m3]", cut), ("fill (placed) [m3]", fill)):
        assert table_value(printed, label, 0) == pytest.approx(value, abs=0.005)
    # the final revision, on the excavator's last map: soil lost on the way leaves less
    # to place than swell x cut, and the free parameter balanced what the site holds now
    desired, part = demo.desired_m(final["number"]), demo.part(final["number"])
    current = demo.survey_m(final["survey_id"])
    needed, available = soil_budget_m3(original, current, desired, part, cell_m)
    volumes = final["volumes"]
    assert (needed, available) == pytest.approx(
        (volumes["needed_m3"], volumes["available_m3"]), abs=1e-5
    )
    assert final["balanced"] and abs(needed - available) <= max(REL_TOL * needed, ABS_TOL_M3)
    cut, fill = cut_fill_m3(original, desired, cell_m)
    assert fill < SWELL * cut
    for label, value in (("cut (bank) [m3]", cut), ("fill (placed) [m3]", fill)):
        assert table_value(printed, label, 1) == pytest.approx(value, abs=0.005)
    # the built surface: the excavator's last map over the drone survey (demo_report.py)
    latest = demo.survey_m(demo.latest_survey_id())
    built = np.where(np.isfinite(latest), latest, original)
    error = mean_normal_error_m(built, desired, part, cell_m)
    assert table_value(printed, "mean |error| overall [m]") == pytest.approx(error, abs=5e-4)
    assert error <= PAPER_ERROR_M
    assert table_value(printed, "  first half of the line [m]") <= PAPER_FIRST_PART_ERROR_M


@pytest.mark.slow
def test_ctrl_c_stops_every_process_the_demo_started(tmp_path):
    out = tmp_path / "demo-out"
    # as from a terminal: a suite started in the background (`make test &`) ignores SIGINT,
    # and a child started so would ignore Ctrl-C too
    proc = demo(out, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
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
