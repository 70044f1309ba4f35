"""The service against the real rosbridge_server (ROS 1), judged by real rospy nodes.

A rospy node (Debian's python3, typed grid_map_msgs/GridMap and nav_msgs/Path) must see the
revision on the standard topics with the GeoTIFF's heights at the same positions; a rospy
node publishing a typed GridMap must make a new revision; a type the server refuses must
show in /readyz and /metrics.
"""

from __future__ import annotations

import io
import json
import re
import time

import numpy as np
import pytest

from .conftest import FRAME, Service, ground_npy, make_site, wait_until

SITE = "real-ros"


def _records(path, topic: str) -> list[dict]:
    if not path.exists():
        return []
    text = path.read_text()
    complete = text[: text.rfind("\n") + 1]  # the node may be half-way through a large record
    lines = [json.loads(line) for line in complete.splitlines() if line.strip()]
    return [r for r in lines if r["topic"] == topic]


def _receiver(real_ros1, out, map_topic="/design/desired_elevation_map", path_topic="/design/path"):
    node = real_ros1.node("receive_design", str(out), map_topic, path_topic)
    assert node.stdout.readline().strip() == "ready", node.stderr.read()
    return node


def _end(node) -> None:
    node.terminate()
    node.communicate(timeout=20)


def _positions_xy(record: dict) -> tuple[np.ndarray, np.ndarray]:
    """x(i), y(j) of every data index, from the message's info alone (grid_map's rule)."""
    (_, size_y, _), (_, size_x, _) = record["layout"][0]
    res = record["resolution"]
    cx, cy = record["position"][:2]
    i = np.arange(size_x)
    j = np.arange(size_y)
    x = cx + record["length_x"] / 2 - res * (i + 0.5)
    y = cy + record["length_y"] / 2 - res * (j + 0.5)
    # data index k = i + j * size_x (Eigen column-major, i along x)
    return np.tile(x, size_y), np.repeat(y, size_x)


def test_a_rospy_node_gets_the_revision_as_typed_gridmap_and_path_equal_to_the_geotiff(
    real_ros1, db_url, tmp_path
):
    import rasterio

    out = tmp_path / "received.jsonl"
    node = _receiver(real_ros1, out)
    service = Service(db_url, rosbridge_url=real_ros1.url, rosbridge_site=SITE)
    try:
        c = service.client()
        design_id = make_site(c, SITE)
        topic = "/design/desired_elevation_map"
        tif = c.get(f"/v1/sites/{SITE}/designs/{design_id}/revisions/1/desired?format=tif")
        assert tif.status_code == 200, tif.text
        stamps = set()
        # a stale latched map of an earlier test may come first: take the one with its path
        assert wait_until(
            lambda: (
                stamps.update(r["stamp_ns"] for r in _records(out, "/design/path"))
                or any(r["stamp_ns"] in stamps for r in _records(out, topic))
            ),
            deadline_s=30,
        )
        gridmap = [r for r in _records(out, topic) if r["stamp_ns"] in stamps][-1]
        path = [r for r in _records(out, "/design/path") if r["stamp_ns"] == gridmap["stamp_ns"]][0]
        assert gridmap["type"] == "grid_map_msgs/GridMap" and path["type"] == "nav_msgs/Path"
        assert gridmap["layers"] == ["desired_elevation", "part", "elevation", "error"]
        assert gridmap["frame_id"] == "map" and gridmap["orientation"] == [0.0, 0.0, 0.0, 1.0]
        assert path["stamp_ns"] == gridmap["stamp_ns"] and path["frame_id"] == "map"
        assert gridmap["outer_start_index"] == 0 and gridmap["inner_start_index"] == 0
        assert gridmap["layout"][0] == [
            ["column_index", FRAME["rows"], FRAME["rows"] * FRAME["cols"]],
            ["row_index", FRAME["cols"], FRAME["cols"]],
        ]
        with rasterio.MemoryFile(tif.content) as mem, mem.open() as ds:
            band = ds.read(1)
            x, y = _positions_xy(gridmap)
            rows, cols = rasterio.transform.rowcol(ds.transform, x, y)
            expected = band[np.asarray(rows), np.asarray(cols)]
            nodata = ds.nodata
        got = np.array([np.nan if v is None else v for v in gridmap["data"][0]], dtype=np.float32)
        if nodata is not None and not np.isnan(nodata):
            expected = np.where(expected == nodata, np.nan, expected)
        assert np.array_equal(got, expected.astype(np.float32), equal_nan=True)
        line = c.get(f"/v1/sites/{SITE}/designs/{design_id}/revisions/1/line").json()
        assert np.allclose(np.asarray(path["xyz"])[:, :2], line["design_line_xy"], atol=1e-9)
        ros = lambda: c.get("/readyz").json()["checks"]["ros"]  # noqa: E731
        assert wait_until(lambda: ros()["published"] == 1, deadline_s=5), ros()
        assert ros()["ok"] and ros()["refused"] == 0
    finally:
        _end(node)
        service.stop()


def test_rostopic_sees_the_path_on_the_standard_topic(real_ros1, db_url):
    service = Service(db_url, rosbridge_url=real_ros1.url, rosbridge_site=SITE)
    try:
        make_site(service.client(), SITE)
        done = real_ros1.command(
            "rostopic", "echo", "-n", "1", "/design/path/header/frame_id", timeout_s=60
        )
        assert done.returncode == 0, done.stderr
        assert done.stdout.splitlines()[0] == '"map"'
        info = real_ros1.command("rostopic", "info", "/design/desired_elevation_map")
        assert "Type: grid_map_msgs/GridMap" in info.stdout, info.stdout
    finally:
        service.stop()


def test_a_typed_gridmap_from_a_rospy_publisher_makes_a_new_revision(real_ros1, db_url, tmp_path):
    service = Service(db_url, rosbridge_url=real_ros1.url, rosbridge_site=SITE)
    node = None
    try:
        c = service.client()
        design_id = make_site(c, SITE)
        z, _ = ground_npy()
        z = z.astype(np.float64)
        z[40:60, 40:80] -= 0.25  # the machine dug a trench
        spec = {
            "resolution": FRAME["resolution_m"],
            "origin_x": FRAME["origin_x_m"],
            "origin_y": FRAME["origin_y_m"],
            "rows": FRAME["rows"],
            "cols": FRAME["cols"],
            "layers": {"elevation": np.float32(z).tolist()},
        }
        (tmp_path / "map.json").write_text(json.dumps(spec))
        node = real_ros1.node("publish_map", "/excavator/elevation_map", str(tmp_path / "map.json"))
        latest = f"/v1/sites/{SITE}/designs/{design_id}/revisions/latest"
        assert wait_until(lambda: c.get(latest).json()["number"] >= 2, deadline_s=60)
        surveys = [
            s for s in c.get(f"/v1/sites/{SITE}/surveys").json() if s["source"] == "excavator"
        ]
        assert len(surveys) == 1
        r = c.get(f"/v1/sites/{SITE}/surveys/{surveys[0]['id']}/map", params={"format": "npy"})
        assert r.status_code == 200, r.text
        stored = np.load(io.BytesIO(r.content))
        assert np.array_equal(stored, np.float32(z))
    finally:
        if node is not None:
            _end(node)
        service.stop()


def test_a_type_the_real_server_refuses_turns_readyz_not_ready_with_its_message(real_ros1, db_url):
    # ROS 2 type names (grid_map_msgs/msg/GridMap) are not valid type strings for ROS 1's
    # rosbridge_server: it refuses the subscribe, every advertise and every publish, and
    # says so only in its log (/rosout_agg), never with a status op.
    service = Service(db_url, rosbridge_url=real_ros1.url, rosbridge_site=SITE, ros_version=2)
    try:
        c = service.client()
        ros = lambda: c.get("/readyz").json()["checks"]["ros"]  # noqa: E731
        assert wait_until(lambda: ros()["connected"], deadline_s=20)
        # the link's own subscribe went out at connect, before rosbridge's log subscriber was
        # up, so its refusal may or may not be seen; a publish waits for the log channel
        make_site(c, SITE)
        posted = time.monotonic()
        assert wait_until(
            lambda: re.match(
                r"rosbridge refused (advertise|publish) on /design/", ros()["last_error"] or ""
            ),
            deadline_s=2.0,
        ), ros()
        waited_s = time.monotonic() - posted
        assert c.get("/readyz").status_code == 503
        assert (
            "Cannot infer topic type" in ros()["last_error"] or "valid type" in ros()["last_error"]
        )
        time.sleep(1.0)  # past the settle time: nothing was accepted
        status = ros()
        assert status["ok"] is False and status["published"] == 0 and status["refused"] >= 4
        assert c.get("/readyz").status_code == 503
        metrics = c.get("/metrics").text
        assert f'embank_ros_published_total{{site="{SITE}"}} 0.0' in metrics
        assert f'embank_ros_ok{{site="{SITE}"}} 0.0' in metrics
        refused = re.search(rf'embank_ros_refused_total{{site="{SITE}"}} (\S+)', metrics)
        assert refused and float(refused.group(1)) == status["refused"]
        assert "is not a valid type string" in real_ros1.log()
        assert waited_s < 2.0
    finally:
        service.stop()


@pytest.mark.parametrize("layers", ["desired_elevation", "desired_elevation,part"])
def test_serve_sends_only_the_layers_asked_for(real_ros1, db_url, tmp_path, layers):
    out = tmp_path / "received.jsonl"
    topic = "/design/desired_elevation_map"
    node = _receiver(real_ros1, out)
    service = Service(db_url, rosbridge_url=real_ros1.url, rosbridge_site=SITE, ros_layers=layers)
    try:
        make_site(service.client(), SITE)
        wanted = layers.split(",")
        assert wait_until(
            lambda: any(r["layers"] == wanted for r in _records(out, topic)), deadline_s=30
        ), [r["layers"] for r in _records(out, topic)]
    finally:
        _end(node)
        service.stop()


def test_the_whole_loop_through_the_real_rosbridge_builds_the_small_embankment(
    real_ros1, db_url, tmp_path
):
    """service -> real rosbridge -> `embank worker --sim` -> real rosbridge -> service."""
    import subprocess
    import sys
    from pathlib import Path

    service = Service(db_url, rosbridge_url=real_ros1.url, rosbridge_site=SITE)
    log = open(tmp_path / "worker.log", "w")  # noqa: SIM115 - closed in finally
    worker = None
    try:
        c = service.client()
        design_id = make_site(c, SITE)
        embank = Path(sys.executable).parent / "embank"
        worker = subprocess.Popen(
            [str(embank), "worker", "--rosbridge", real_ros1.url, "--sim", "--publish-hz", "2"],
            stdout=log,
            stderr=subprocess.STDOUT,
        )
        progress = f"/v1/sites/{SITE}/designs/{design_id}/progress"
        latest = f"/v1/sites/{SITE}/designs/{design_id}/revisions/latest"

        def built() -> bool:
            r = c.get(progress)
            return r.status_code == 200 and r.json()["moved_share"] > 0.8

        assert wait_until(built, deadline_s=240), (tmp_path / "worker.log").read_text()[-3000:]
        assert c.get(latest).json()["number"] >= 3
        surveys = c.get(f"/v1/sites/{SITE}/surveys").json()
        assert sum(s["source"] == "excavator" for s in surveys) >= 2
        ros = c.get("/readyz").json()["checks"]["ros"]
        assert ros["ok"] and ros["received"] >= 2 and ros["refused"] == 0
    finally:
        if worker is not None:
            worker.terminate()
            worker.wait(30)
        log.close()
        service.stop()


def test_the_readme_site_goes_to_rospy_as_one_plain_gridmap(real_ros1, db_url, tmp_path):
    """The README's 36 m x 30 m site at 0.1 m with examples/s-curve.json: no tiles at all."""
    import rasterio

    from .conftest import EXAMPLE

    rows, cols = 300, 360
    out = tmp_path / "received.jsonl"
    node = _receiver(real_ros1, out)
    service = Service(db_url, rosbridge_url=real_ros1.url, rosbridge_site="s-curve")
    try:
        c = service.client()
        frame = {
            "origin_x_m": 0.0,
            "origin_y_m": 0.0,
            "resolution_m": 0.1,
            "rows": rows,
            "cols": cols,
        }
        assert c.post("/v1/sites", json={"name": "s-curve", "frame": frame}).status_code == 201
        x = (np.arange(cols) + 0.5) * 0.1
        y = (np.arange(rows) + 0.5) * 0.1
        z = (400.0 + 0.3 * np.sin(x / 5.0)[None, :] + 0.2 * np.cos(y / 4.0)[:, None]).astype(
            np.float32
        )
        buf = io.BytesIO()
        np.save(buf, z)
        r = c.post(
            "/v1/sites/s-curve/surveys",
            params={"source": "drone", "format": "npy"},
            content=buf.getvalue(),
            headers={"Content-Type": "application/x-npy"},
        )
        assert r.status_code == 201, r.text
        spec = json.loads(EXAMPLE.read_text())
        r = c.post("/v1/sites/s-curve/designs", json={"name": "s-curve", "spec": spec})
        assert r.status_code == 201, r.text
        design_id = r.json()["id"]
        topic = "/design/desired_elevation_map"
        assert wait_until(
            lambda: any(len(rec["data"][0]) == rows * cols for rec in _records(out, topic)),
            deadline_s=60,
        )
        gridmap = [rec for rec in _records(out, topic) if len(rec["data"][0]) == rows * cols][-1]
        assert gridmap["layers"] == ["desired_elevation", "part", "elevation", "error"]
        info = real_ros1.command("rostopic", "list")
        assert f"{topic}/tile_0" not in info.stdout.split(), info.stdout
        tif = c.get(f"/v1/sites/s-curve/designs/{design_id}/revisions/1/desired?format=tif")
        with rasterio.MemoryFile(tif.content) as mem, mem.open() as ds:
            x_m, y_m = _positions_xy(gridmap)
            rr, cc = rasterio.transform.rowcol(ds.transform, x_m, y_m)
            expected = ds.read(1)[np.asarray(rr), np.asarray(cc)]
        got = np.array([np.nan if v is None else v for v in gridmap["data"][0]], dtype=np.float32)
        assert np.array_equal(got, expected.astype(np.float32), equal_nan=True)
    finally:
        _end(node)
        service.stop()
