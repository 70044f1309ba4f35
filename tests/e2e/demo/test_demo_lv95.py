"""`embank demo --small --site lv95`: the whole loop on the S-curve moved to CH1903+ / LV95
(EPSG:2056): the machine works in local coordinates, everything stored is in LV95 metres."""

from __future__ import annotations

import re

import httpx
import pytest

from embank.processes import start_service, stop

from .test_demo import alive, child_pids, demo

ORIGIN = (2683100.0, 1247200.0)


@pytest.mark.slow
def test_the_small_demo_builds_on_the_lv95_site_and_stores_lv95_coordinates(tmp_path):
    out = tmp_path / "demo-out"
    proc = demo(out, "--site", "lv95")
    printed, _ = proc.communicate(timeout=280)
    assert proc.returncode == 0, printed
    track = re.search(
        r"track    heap1: (\d+) poses over ROS, last at x ([\d.]+) m, y ([\d.]+) m", printed
    )
    assert track is not None, printed
    assert (
        ORIGIN[0] < float(track[2]) < ORIGIN[0] + 36
        and ORIGIN[1] < float(track[3]) < ORIGIN[1] + 30
    )
    pids = child_pids(printed)
    assert len(pids) == 3 and not any(alive(pid) for pid in pids)
    (tmp_path / "reread").mkdir()
    child, url = start_service(f"sqlite:///{out / 'embank.db'}", log_dir=tmp_path / "reread")
    try:
        with httpx.Client(base_url=url + "/v1/sites/lv95", timeout=60) as http:
            frame = httpx.get(url + "/v1/sites/lv95").raise_for_status().json()["frame"]
            assert (frame["crs"], frame["origin_x_m"], frame["origin_y_m"]) == (
                "EPSG:2056",
                *ORIGIN,
            )
            machine = http.get("/machines").raise_for_status().json()[0]
            assert (machine["frame_id"], machine["coordinates"]) == ("map", "local")
            poses = http.get("/machines/heap1/poses").raise_for_status().json()
            assert len(poses) == int(track[1])
            assert all(ORIGIN[0] - 10 < p["x_m"] < ORIGIN[0] + 46 for p in poses)
            assert all(ORIGIN[1] - 10 < p["y_m"] < ORIGIN[1] + 40 for p in poses)
            sent = http.get("/machines/heap1/surveys").raise_for_status().json()
            assert len(sent) >= 1  # the machine's local maps landed on the LV95 grid
    finally:
        stop(child)
