"""HTTP mode: the worker builds the active design through the REST API and the SSE stream."""

from __future__ import annotations

import threading

from embank.clients.design_client import sse_fields as parse_sse
from embank.worker.http import HttpWorker
from embank.worker.sim import SimExcavator

from .conftest import Service, make_site, wait_until


def test_sse_parser_reads_ids_events_and_multiline_data():
    lines = ["id: 4", "event: revision", 'data: {"a":', "data: 1}", "", ": ping", "", "data: x", ""]
    assert list(parse_sse(lines)) == [("4", "revision", '{"a":\n1}'), ("4", "message", "x")]


def test_http_worker_builds_the_design_and_revisions_flow_both_ways(db_url):
    service = Service(db_url)
    try:
        with service.client() as c:
            design_id = make_site(c, "http-site")
            worker = HttpWorker(
                service.url,
                token=service.token,
                site="http-site",
                machine=SimExcavator(seed=0),
                publish_hz=0.5,
            )
            stop = threading.Event()
            thread = threading.Thread(target=worker.run, args=(stop,), daemon=True)
            thread.start()
            try:
                assert wait_until(lambda: worker.adopted[:1] == [1], deadline_s=30)
                assert wait_until(lambda: len(worker.adopted) >= 2, deadline_s=60), (
                    worker.last_error
                )
                assert wait_until(lambda: worker.machine.progress().done, deadline_s=120)
            finally:
                stop.set()
                thread.join(20)
            surveys = c.get("/v1/sites/http-site/surveys").json()
            assert sum(s["source"] == "excavator" for s in surveys) == worker.uploaded >= 1
            revisions = c.get(f"/v1/sites/http-site/designs/{design_id}/revisions").json()
            assert revisions[-1]["cause"] == "survey" and len(revisions) >= 2
            progress = c.get(f"/v1/sites/http-site/designs/{design_id}/progress").json()
            assert progress["moved_share"] > 0.3
    finally:
        service.stop()


def test_http_worker_reports_the_machines_pose_on_its_driving_path(db_url):
    import numpy as np
    import shapely

    service = Service(db_url)
    try:
        with service.client() as c:
            design_id = make_site(c, "pose-site")
            body = {"name": "heap1", "ros_namespace": "/heap1", "design_id": design_id}
            assert c.post("/v1/sites/pose-site/machines", json=body).status_code == 201
            worker = HttpWorker(
                service.url,
                token=service.token,
                site="pose-site",
                machine=SimExcavator(seed=0),
                publish_hz=20.0,
                max_cycles=6,
                machine_name="heap1",
            )
            stop = threading.Event()
            thread = threading.Thread(target=worker.run, args=(stop,), daemon=True)
            thread.start()
            thread.join(120)
            stop.set()
            assert not thread.is_alive() and worker.poses_sent >= 2, worker.last_error
            poses = c.get("/v1/sites/pose-site/machines/heap1/poses").json()
            path = c.get(f"/v1/sites/pose-site/designs/{design_id}/revisions/1/driving-path").json()
    finally:
        service.stop()
    assert len(poses) == worker.poses_sent
    line = shapely.LineString(np.asarray(path["path_xy_m"]))
    # the machine starts at the path's start, heading along it (Mission), and stands
    # near the path it follows by pure pursuit after that
    first = poses[0]
    start = np.asarray(path["path_xy_m"][0])
    assert np.hypot(first["x_m"] - start[0], first["y_m"] - start[1]) < 1e-9
    at = shapely.points([p["x_m"] for p in poses], [p["y_m"] for p in poses])
    assert shapely.distance(line, at).max() < 0.5
