"""The machine on the map through the API: a revision's driving path (as the worker plans
it) and the poses a machine reports, stored in order and sent as ``pose`` events, with the
real design package (on SQLite; test_atomic_errors.py writes poses on PostgreSQL too)."""

from __future__ import annotations

import json
import math
import uuid

import numpy as np
import pytest
import shapely
from svc_helpers import start_server

from embank.design.synthetic import s_curve_spec_doc, sloping_site
from embank.fabrication.driving_path import offset_line
from embank.schemas.maps import MapPayload

# one pytest-xdist worker runs the module (--dist loadgroup): its module fixtures are made once
pytestmark = pytest.mark.xdist_group("machine_track")
RES_M = 0.2


@pytest.fixture(scope="module")
def real(tmp_path_factory):
    """(server, admin client, site name, design id) with the S-curve at revision 1."""
    url = f"sqlite:///{tmp_path_factory.mktemp('track') / 'track.db'}"
    server = start_server(url, design_engine="embank.service.pipeline.engine:DesignPackageEngine")
    ground = sloping_site(resolution_m=RES_M)
    site = f"track-{uuid.uuid4().hex[:6]}"
    client = server.client(server.admin_token)
    try:
        frame = {"origin_x_m": 0.0, "origin_y_m": 0.0, "resolution_m": RES_M}
        frame |= {"rows": ground.frame.rows, "cols": ground.frame.cols}
        assert client.post("/v1/sites", json={"name": site, "frame": frame}).status_code == 201
        r = client.post(
            f"/v1/sites/{site}/surveys",
            content=MapPayload.from_domain(ground).model_dump_json(),
            headers={"Content-Type": "application/json"},
        )
        assert r.status_code == 201, r.text
        r = client.post(f"/v1/sites/{site}/designs", json={"name": "s", "spec": s_curve_spec_doc()})
        assert r.status_code == 201, r.text
        yield server, client, site, r.json()["id"]
    finally:
        client.close()
        server.stop()


def _npy(client, path):
    import io

    r = client.get(path, params={"format": "npy"})
    r.raise_for_status()
    return np.load(io.BytesIO(r.content))


def test_driving_path_is_the_design_line_offset_by_its_stated_offset(real):
    _, c, site, design_id = real
    base = f"/v1/sites/{site}/designs/{design_id}/revisions/1"
    r = c.get(f"{base}/driving-path")
    assert r.status_code == 200, r.text
    doc = r.json()
    line = np.asarray(c.get(f"{base}/line").json()["design_line_xy"])
    path = np.asarray(doc["path_xy_m"])
    assert doc["base"] == "design_line" and doc["revision"] == 1
    # every vertex lies at the stated offset from the design line, on one side of it ...
    dist = shapely.distance(shapely.LineString(line), shapely.points(path))
    assert np.allclose(dist, abs(doc["offset_m"]), atol=1e-6), (dist.min(), dist.max())
    assert np.array_equal(path, offset_line(line, doc["offset_m"]))
    assert doc["length_m"] == pytest.approx(float(np.hypot(*np.diff(path, axis=0).T).sum()))
    # ... with every worked cell (swale 1, front face 2) in the arm's reach, and clear of
    # the footprint (the planner checks every 7th cell: allow one cell's diagonal)
    part = _npy(c, f"{base}/parts")
    rows, cols = np.indices(part.shape)
    xy = np.column_stack([(cols.ravel() + 0.5) * RES_M, (rows.ravel() + 0.5) * RES_M])
    to_path = shapely.distance(shapely.LineString(path), shapely.points(xy)).reshape(part.shape)
    assert to_path[np.isin(part, (1, 2))].max() <= doc["reach_max_m"]
    assert to_path[part > 0].min() >= doc["clearance_m"] - RES_M * math.sqrt(2)


def test_driving_path_of_a_missing_revision_is_a_404_problem(real):
    _, c, site, design_id = real
    r = c.get(f"/v1/sites/{site}/designs/{design_id}/revisions/99/driving-path")
    assert r.status_code == 404
    assert r.headers["content-type"].startswith("application/problem+json")


def _machine(c, site, design_id) -> str:
    name = f"heap_{uuid.uuid4().hex[:6]}"
    body = {"name": name, "ros_namespace": f"/{name}", "design_id": design_id}
    assert c.post(f"/v1/sites/{site}/machines", json=body).status_code == 201
    return name


def _pose_events(server, site, machine: str, count: int) -> list[dict]:
    """The first ``count`` pose events of a machine in the site's stream (from its start)."""
    found = []
    with (
        server.client(server.admin_token) as c,
        c.stream("GET", f"/v1/sites/{site}/events", params={"after": 0}) as r,
    ):
        kind = None
        for line in r.iter_lines():
            if line.startswith("event:"):
                kind = line.split(":", 1)[1].strip()
            elif line.startswith("data:") and kind == "pose":
                event = json.loads(line.split(":", 1)[1])
                found += [event] if event["machine"] == machine else []
                if len(found) == count:
                    return found
    return found


def test_poses_are_stored_in_order_wrapped_and_sent_as_events(real):
    server, c, site, design_id = real
    name = _machine(c, site, design_id)
    url = f"/v1/sites/{site}/machines/{name}/poses"
    sent = [(5.0, 3.0, 0.25), (5.5, 3.2, 1.5 * math.pi), (6.0, 3.4, -7.0)]
    ids = []
    for x, y, h in sent:
        r = c.post(url, json={"x_m": x, "y_m": y, "heading_rad": h})
        assert r.status_code == 201, r.text
        ids.append(r.json()["id"])
    track = c.get(url).json()
    assert [p["id"] for p in track] == ids
    assert [(p["x_m"], p["y_m"]) for p in track] == [(x, y) for x, y, _ in sent]
    # headings wrapped to (-pi, pi]: 3 pi / 2 is -pi / 2, -7 is -7 + 2 pi
    assert [p["heading_rad"] for p in track] == pytest.approx(
        [0.25, -math.pi / 2, -7 + 2 * math.pi]
    )
    assert all(p["machine"] == name and p["design_id"] == design_id for p in track)
    assert [p["id"] for p in c.get(url, params={"limit": 2}).json()] == ids[1:]
    assert [p["id"] for p in c.get(url, params={"after": ids[0]}).json()] == ids[1:]
    events = _pose_events(server, site, name, len(ids))
    assert [e["id"] for e in events] == ids
    assert events[1]["heading_rad"] == pytest.approx(-math.pi / 2)


@pytest.mark.parametrize(
    ("body", "status", "says"),
    [
        ('{"x_m": 1, "y_m": 2, "heading_rad": NaN}', 422, "heading_rad"),
        ('{"x_m": 1, "y_m": 2}', 422, "heading_rad"),
        ('{"x_m": 1, "y_m": 2, "heading_rad": 0, "z": 1}', 422, "z"),
        ('{"x_m": 1000, "y_m": 2, "heading_rad": 0}', 422, "off site"),
    ],
)
def test_a_bad_pose_gets_a_422_problem_naming_it_and_stores_nothing(real, body, status, says):
    _, c, site, design_id = real
    name = _machine(c, site, design_id)
    url = f"/v1/sites/{site}/machines/{name}/poses"
    r = c.post(url, content=body, headers={"Content-Type": "application/json"})
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith("application/problem+json")
    assert says in r.text
    assert c.get(url).json() == []


def test_poses_of_an_unknown_machine_and_a_viewer_are_refused(real):
    _, c, site, design_id = real
    r = c.post(
        f"/v1/sites/{site}/machines/nobody/poses", json={"x_m": 1, "y_m": 1, "heading_rad": 0}
    )
    assert r.status_code == 404 and "nobody" in r.json()["detail"]
    name = _machine(c, site, design_id)
    viewer = c.post("/v1/tokens", json={"role": "viewer", "sites": [site]}).json()["token"]
    r = c.post(
        f"/v1/sites/{site}/machines/{name}/poses",
        json={"x_m": 1, "y_m": 1, "heading_rad": 0},
        headers={"Authorization": f"Bearer {viewer}"},
    )
    assert r.status_code == 403
