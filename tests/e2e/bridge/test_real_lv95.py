"""A site in CH1903+ / LV95 (EPSG:2056) through the real rosbridge_server (ROS 1).

The machine gets its maps in local coordinates (site less the local origin 2683100 /
1247200) and the transform from ``epsg_2056`` on /tf_static. A rospy node draws the desired
map's cell centres the way RViz's grid_map plugin does, through float32: every one must be
distinct and, moved by the transform, lie within 1 mm of where the revision's GeoTIFF puts
it. A map the machine sends in another frame is refused with the reason in /readyz, in the
machine's status and on /metrics; one in its frame lands on the site. The simulated worker
builds the small S-curve there.
"""

from __future__ import annotations

import io
import json
import threading

import numpy as np

from embank.bridge.ros_client import RosClient
from embank.worker.ros import RosWorker
from embank.worker.sim import SimExcavator

from .conftest import Service, small_spec, wait_until
from .test_real_rosbridge import _end, _receiver, _records

SITE = "lv95"
ORIGIN = (2683100.0, 1247200.0)
FRAME = {
    "origin_x_m": ORIGIN[0],
    "origin_y_m": ORIGIN[1],
    "resolution_m": 0.2,
    "rows": 100,
    "cols": 180,
    "crs": "EPSG:2056",
}
NS = "/lv95a"


def _lv95_site(c) -> int:
    """The site, a survey of a gentle plane and the small S-curve moved onto it; the design."""
    assert c.post("/v1/sites", json={"name": SITE, "frame": FRAME}).status_code == 201
    x = ORIGIN[0] + (np.arange(FRAME["cols"]) + 0.5) * FRAME["resolution_m"]
    z = np.tile(451.0 + 0.01 * (x - ORIGIN[0]), (FRAME["rows"], 1)).astype(np.float32)
    buf = io.BytesIO()
    np.save(buf, z)
    r = c.post(
        f"/v1/sites/{SITE}/surveys",
        params={"source": "drone", "format": "npy"},
        content=buf.getvalue(),
        headers={"Content-Type": "application/x-npy"},
    )
    assert r.status_code == 201, r.text
    spec = small_spec()
    spec["design_line"]["points"] = [
        [ORIGIN[0] + x, ORIGIN[1] + y] for x, y in spec["design_line"]["points"]
    ]
    r = c.post(f"/v1/sites/{SITE}/designs", json={"name": "small", "spec": spec})
    assert r.status_code == 201, r.text
    return r.json()["id"]


def _add_machine(c, design_id: int) -> dict:
    body = {"name": "heap1", "ros_namespace": NS, "ros_version": 1, "design_id": design_id}
    r = c.post(f"/v1/sites/{SITE}/machines", json=body)
    assert r.status_code == 201, r.text
    assert (r.json()["frame_id"], r.json()["coordinates"]) == ("map", "local")
    return r.json()


def _rviz_centres_xy(record: dict) -> tuple[np.ndarray, np.ndarray]:
    """Each data index's cell centre as grid_map_rviz_plugin draws it: grid_map's
    getPosition in double from the message's info, then the float32 of an Ogre::Vector3."""
    (_, size_y, _), (_, size_x, _) = record["layout"][0]
    res = record["resolution"]
    cx, cy = record["position"][:2]
    x = cx + record["length_x"] / 2 - res * (np.arange(size_x) + 0.5)
    y = cy + record["length_y"] / 2 - res * (np.arange(size_y) + 0.5)
    return np.tile(x, size_y).astype(np.float32), np.repeat(y, size_x).astype(np.float32)


def test_an_lv95_map_reaches_rospy_local_distinct_in_float32_and_within_1_mm_after_tf(
    real_ros1, db_url, tmp_path
):
    import rasterio

    maps_out, tf_out = tmp_path / "maps.jsonl", tmp_path / "tf.jsonl"
    node = _receiver(real_ros1, maps_out, f"{NS}/design/desired_elevation_map", f"{NS}/design/path")
    tf_node = real_ros1.node("receive_tf", str(tf_out))
    assert tf_node.stdout.readline().strip() == "ready", tf_node.stderr.read()
    service = Service(db_url, rosbridge_url=real_ros1.url)
    try:
        c = service.client()
        design_id = _lv95_site(c)
        _add_machine(c, design_id)
        topic = f"{NS}/design/desired_elevation_map"
        assert wait_until(lambda: _records(maps_out, topic), deadline_s=30)
        gridmap = _records(maps_out, topic)[-1]
        assert gridmap["frame_id"] == "map"
        assert max(abs(v) for v in gridmap["position"][:2]) < 40  # local, not 7 digits
        tf = lambda: [json.loads(line) for line in tf_out.read_text().splitlines()]  # noqa: E731
        assert wait_until(lambda: tf_out.exists() and tf(), deadline_s=30)
        transforms = {t["child"]: t for t in tf()[-1]["transforms"]}
        assert tf()[-1]["type"] == "tf2_msgs/TFMessage"
        to_map = transforms["map"]
        assert to_map["parent"] == "epsg_2056" and to_map["rotation"] == [0.0, 0.0, 0.0, 1.0]
        assert to_map["translation"] == [ORIGIN[0], ORIGIN[1], 0.0]

        x32, y32 = _rviz_centres_xy(gridmap)
        assert len(np.unique(x32)) == FRAME["cols"] and len(np.unique(y32)) == FRAME["rows"]
        # the same cells drawn in LV95 metres would collapse (0.25 m float32 steps)
        x_lv95 = (x32.astype(np.float64) + ORIGIN[0]).astype(np.float32)
        assert len(np.unique(x_lv95)) < FRAME["cols"]
        east = x32.astype(np.float64) + to_map["translation"][0]
        north = y32.astype(np.float64) + to_map["translation"][1]
        tif = c.get(f"/v1/sites/{SITE}/designs/{design_id}/revisions/1/desired?format=tif")
        assert tif.status_code == 200, tif.text
        with rasterio.MemoryFile(tif.content) as mem, mem.open() as ds:
            assert ds.crs.to_epsg() == 2056
            band = ds.read(1)
            rows, cols = rasterio.transform.rowcol(ds.transform, east, north)
            centre_e, centre_n = rasterio.transform.xy(ds.transform, rows, cols)
            nodata = ds.nodata
        error_m = np.hypot(east - np.asarray(centre_e), north - np.asarray(centre_n))
        assert error_m.max() <= 1e-3, error_m.max()
        expected = band[np.asarray(rows), np.asarray(cols)].astype(np.float32)
        if nodata is not None and not np.isnan(nodata):
            expected = np.where(expected == nodata, np.nan, expected)
        got = np.array([np.nan if v is None else v for v in gridmap["data"][0]], dtype=np.float32)
        assert np.array_equal(got, expected, equal_nan=True)
        print(
            f"cells {len(x32)}: distinct x {len(np.unique(x32))}/{FRAME['cols']} "
            f"(LV95 float32: {len(np.unique(x_lv95))}), max error {error_m.max() * 1e3:.4f} mm"
        )
    finally:
        _end(node)
        _end(tf_node)
        service.stop()


def _publish_map(real_ros1, tmp_path, frame_id: str, origin: tuple[float, float], z):
    spec = {
        "resolution": FRAME["resolution_m"],
        "origin_x": origin[0],
        "origin_y": origin[1],
        "rows": FRAME["rows"],
        "cols": FRAME["cols"],
        "frame_id": frame_id,
        "layers": {"elevation": z.tolist()},
    }
    path = tmp_path / f"map-{frame_id}.json"
    path.write_text(json.dumps(spec))
    node = real_ros1.node("publish_map", f"{NS}/excavator/elevation_map", str(path))
    assert node.stdout.readline().strip() == "published", node.stderr.read()
    return node


def test_a_map_in_another_frame_is_refused_in_readyz_and_one_in_the_machines_lands(
    real_ros1, db_url, tmp_path
):
    service = Service(db_url, rosbridge_url=real_ros1.url)
    nodes = []
    try:
        c = service.client()
        _add_machine(c, _lv95_site(c))
        z = np.full((FRAME["rows"], FRAME["cols"]), 451.25)
        heap1 = lambda: c.get("/readyz").json()["checks"]["ros"]["machines"]["heap1"]  # noqa: E731
        assert wait_until(lambda: heap1()["published"] >= 1, deadline_s=30), heap1()
        nodes.append(_publish_map(real_ros1, tmp_path, "epsg_2056", ORIGIN, z))
        assert wait_until(lambda: heap1()["wrong_frame"] == 1, deadline_s=30), heap1()
        status = heap1()
        assert not status["ok"] and "'epsg_2056'" in status["last_error"]
        assert "'map'" in status["last_error"]
        assert c.get("/readyz").status_code == 503
        assert c.get(f"/v1/sites/{SITE}/machines/heap1/surveys").json() == []
        assert status["input_refused"] == {"frame": 1} and status["received"] == 0
        # the machine's own status says why, as /metrics counts it
        machine = c.get(f"/v1/sites/{SITE}/machines").json()[0]
        assert machine["name"] == "heap1" and machine["input"]["refused"] == {"frame": 1}
        last = machine["input"]["last_refusal"]
        assert last["reason"] == "frame" and "'epsg_2056'" in last["detail"]
        assert "'map'" in last["detail"]
        metrics = c.get("/metrics").text
        assert 'embank_machine_input_refused_total{reason="frame",site="lv95"} 1.0' in metrics
        _end(nodes.pop())
        nodes.append(_publish_map(real_ros1, tmp_path, "map", (0.0, 0.0), z))
        sent = f"/v1/sites/{SITE}/machines/heap1/surveys"
        assert wait_until(lambda: len(c.get(sent).json()) == 1, deadline_s=30)
        assert wait_until(lambda: heap1()["ok"], deadline_s=10), heap1()
        survey_id = c.get(sent).json()[0]
        r = c.get(f"/v1/sites/{SITE}/surveys/{survey_id}/map?format=npy")
        assert r.status_code == 200, r.text
        assert np.array_equal(np.load(io.BytesIO(r.content)), z.astype(np.float32))
    finally:
        for node in nodes:
            _end(node)
        service.stop()


def test_the_simulated_worker_builds_the_small_s_curve_on_the_lv95_site(real_ros1, db_url):
    service = Service(db_url, rosbridge_url=real_ros1.url)
    stop = threading.Event()
    client = None
    thread = None
    try:
        c = service.client()
        design_id = _lv95_site(c)
        _add_machine(c, design_id)
        client = RosClient(real_ros1.url, initial_delay_s=0.2, max_delay_s=1.0).start()
        worker = RosWorker(
            client,
            SimExcavator(seed=0),
            desired_topic=f"{NS}/design/desired_elevation_map",
            path_topic=f"{NS}/design/path",
            excavator_topic=f"{NS}/excavator/elevation_map",
            progress_topic=f"{NS}/excavator/progress",
            pose_topic=f"{NS}/excavator/pose",
        ).start()
        thread = threading.Thread(target=worker.run, args=(stop,), daemon=True)
        thread.start()
        assert wait_until(lambda: worker.machine.revision == 1, deadline_s=30)
        assert worker.frame_id == "map" and worker.held.maps.frame.origin_x_m < 40
        assert wait_until(lambda: worker.machine.progress().done, deadline_s=240)
        progress = c.get(f"/v1/sites/{SITE}/designs/{design_id}/progress").json()
        # the share of the footprint's volume: the back face, out of the arm's reach in the
        # paper's work zone (fabrication/reach.py), stays unbuilt (0.277 in one run, above 0.3 in
        # the others seen)
        assert progress["moved_share"] > 0.2, progress
        poses = c.get(f"/v1/sites/{SITE}/machines/heap1/poses").json()
        assert poses, "no pose came back"
        for p in poses:  # back in LV95 metres, on the site
            assert ORIGIN[0] - 10 <= p["x_m"] <= ORIGIN[0] + 46, p
            assert ORIGIN[1] - 10 <= p["y_m"] <= ORIGIN[1] + 30, p
        heap1 = c.get("/readyz").json()["checks"]["ros"]["machines"]["heap1"]
        assert heap1["wrong_frame"] == 0 and heap1["received"] >= 1, heap1
    finally:
        stop.set()
        if thread is not None:
            thread.join(20)
        if client is not None:
            client.stop()
        service.stop()
