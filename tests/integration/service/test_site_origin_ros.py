"""The site's stored local origin on the ROS side and in the mesh files: a service started with
``--ros-site`` before the site exists takes the site's frames once it is created, and a new
origin re-publishes /tf_static and the newest revision in it (against the local relay).

Each test stands alone, in any order and on any xdist worker: the module's server links a site
of a name of its own, created once by the ``ros_site`` fixture; the tests that need no ROS site
link use sites of their own; no test changes the ground's column 0, which the expected heights
read."""

from __future__ import annotations

import functools
import struct

import numpy as np
import pytest
from svc_helpers import map_json, start_server, wait_revision
from test_site_origin import LV95, ORIGIN, PAD, lv95_ground

from embank.bridge.frames import TF_TYPE, transforms_of
from embank.design.mesh_files import read_origin_m
from tests.support.names import unique
from tests.support.polling import wait_until

pytestmark = pytest.mark.xdist_group("site_origin_ros")  # one server for the module

_wait = functools.partial(wait_until, deadline_s=20.0)
MOVED = {"x_m": 2683000.0, "y_m": 1247000.0, "z_m": 0.0}


@pytest.fixture(scope="module")
def running(tmp_path_factory):
    """(service, desired maps got, /tf_static messages got, excavator client, site name): the
    service runs the ROS link of the site named, which does not exist yet."""
    from embank.bridge.relay import RelayThread
    from embank.bridge.ros_client import RosClient

    relay = RelayThread().start()
    db = tmp_path_factory.mktemp("origin") / "o.db"
    site = unique("origin-ros")
    server = start_server(
        f"sqlite:///{db}",
        rosbridge_url=relay.url,
        rosbridge_site=site,
        design_engine="svc_standin_engine:ExportingStandinEngine",
    )
    excavator = RosClient(relay.url).start()
    assert excavator.wait_connected()
    maps: list = []
    tfs: list = []
    excavator.subscribe_map("/design/desired_elevation_map", maps.append, expect_manifest=True)
    excavator.subscribe("/tf_static", TF_TYPE[1], tfs.append)
    yield server, maps, tfs, excavator, site
    excavator.stop()
    server.stop()
    relay.stop()


def _site_with_design(client, site: str, origin: dict | None = None) -> int:
    """Create site on LV95 (at origin), give it lv95_ground and a PAD design, wait for the
    design's revision 1; the design's id."""
    body = {"name": site, "frame": LV95, **({} if origin is None else {"local_origin": origin})}
    assert client.post("/v1/sites", json=body).status_code == 201
    up = client.post(
        f"/v1/sites/{site}/surveys",
        content=map_json(lv95_ground()),
        headers={"Content-Type": "application/json"},
    )
    assert up.status_code == 201, up.text
    design = client.post(f"/v1/sites/{site}/designs", json={"name": "d", "spec": {"pad": PAD}})
    assert design.status_code == 201, design.text
    wait_revision(client, site, design.json()["id"], 1)
    return design.json()["id"]


@pytest.fixture(scope="module")
def ros_site(running):
    """(design id, the first revision-1 map sent, the site's transform then): the linked site,
    created at ORIGIN after the service started, with its design's revision 1 on ROS."""
    server, maps, tfs, _, site = running
    with server.client(server.admin_token) as c:
        design_id = _site_with_design(c, site, ORIGIN)
    assert _wait(lambda: any(m.revision == 1 for m in maps))
    assert _wait(lambda: _translation(tfs) is not None)
    return design_id, next(m for m in maps if m.revision == 1), _translation(tfs)


def _translation(tfs: list) -> tuple[str, tuple[float, float, float]] | None:
    return transforms_of(tfs[-1]).get("map") if tfs else None


def _local_origin_of_map(received) -> tuple[float, float]:
    f = received.maps.map("desired_elevation").frame
    return f.origin_x_m, f.origin_y_m


def _wait_map_at(maps: list, seen: int, x0_m: float):
    """The first map after the first seen whose local origin's x is x0_m (a republish of an
    earlier move may come first)."""

    def found():
        return next((m for m in maps[seen:] if abs(_local_origin_of_map(m)[0] - x0_m) < 1e-9), None)

    assert _wait(lambda: found() is not None)
    return found()


def test_the_ros_site_link_takes_the_frames_of_a_site_created_after_it_started(ros_site):
    _, sent, translation = ros_site
    assert translation == ("epsg_2056", (2683050.125, 1247150.3, 400.5))
    x0, y0 = _local_origin_of_map(sent)
    np.testing.assert_allclose(
        [x0, y0], [2683100.4 - 2683050.125, 1247200.6 - 1247150.3], rtol=0, atol=1e-9
    )
    heights = sent.maps.map("desired_elevation").z_m
    assert heights[:, 0].tolist() == [49.5] * 4  # outside the pad: 450 m less the origin's z


def test_a_new_local_origin_republishes_the_transform_and_the_revision(running, ros_site):
    server, maps, tfs, _, site = running
    seen = len(maps)
    with server.client(server.admin_token) as c:  # MOVED: no other test's origin
        r = c.patch(f"/v1/sites/{site}", json={"local_origin": MOVED})
        assert r.status_code == 200, r.text
    assert _wait(lambda: _translation(tfs) == ("epsg_2056", (2683000.0, 1247000.0, 0.0)))
    sent = _wait_map_at(maps, seen, 2683100.4 - 2683000.0)
    x0, y0 = _local_origin_of_map(sent)
    np.testing.assert_allclose([x0, y0], [100.4, 200.6], rtol=0, atol=1e-9)
    assert sent.maps.map("desired_elevation").z_m[:, 0].tolist() == [450.0] * 4


def _stl_vertices(data: bytes) -> np.ndarray:
    """(3 * triangles, 3) float32 vertices of a binary STL."""
    (count,) = struct.unpack_from("<I", data, 80)
    rows = np.frombuffer(
        data,
        dtype=np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")]),
        count=count,
        offset=84,
    )
    return rows["v"].reshape(-1, 3)


def test_the_stl_measures_from_the_sites_origin_and_names_it(running):
    server, _, _, _, _ = running
    site = unique("origin-stl")
    origin = {"x_m": 2683100.0, "y_m": 1247200.0, "z_m": 450.0}
    with server.client(server.admin_token) as c:
        design_id = _site_with_design(c, site, ORIGIN)
        url = f"/v1/sites/{site}/designs/{design_id}/revisions/1/desired"
        before = c.get(url, params={"format": "stl"})
        assert before.status_code == 200, before.text
        assert c.patch(f"/v1/sites/{site}", json={"local_origin": origin}).status_code == 200
        after = c.get(url, params={"format": "stl"})
        assert after.status_code == 200, after.text
        stale = c.get(
            url, params={"format": "stl"}, headers={"If-None-Match": before.headers["etag"]}
        )
    assert after.headers["etag"] != before.headers["etag"] and stale.status_code == 200
    assert after.headers["cache-control"] == "private, no-cache"
    assert "-desired-E2683100-N1247200-Z450.stl" in after.headers["content-disposition"]
    assert read_origin_m(after.content).tolist() == [2683100.0, 1247200.0, 450.0]
    vertices = _stl_vertices(after.content).astype(np.float64)
    # the cell centres less the origin (0.9 .. 4.9 east, 1.1 .. 4.1 north) as float32
    assert sorted(set(vertices[:, 0].tolist())) == [
        float(np.float32((2683100.4 - 2683100.0) + i + 0.5)) for i in range(5)
    ]
    assert sorted(set(vertices[:, 1].tolist())) == [
        float(np.float32((1247200.6 - 1247200.0) + j + 0.5)) for j in range(4)
    ]
    assert vertices[:, 2].min() == 0.0  # column 0 at 450 m, the origin's height


def test_a_machine_link_starts_in_the_stored_origin_and_follows_a_new_one(running, ros_site):
    server, _, _, excavator, site = running
    design_id, _, _ = ros_site
    stored = {"x_m": 2683080.0, "y_m": 1247180.0, "z_m": 0.0}  # not ORIGIN: the move shows
    got: list = []
    excavator.subscribe_map("/heap9/design/desired_elevation_map", got.append, expect_manifest=True)
    with server.client(server.admin_token) as c:
        assert c.patch(f"/v1/sites/{site}", json={"local_origin": stored}).status_code == 200
        body = {"name": "heap9", "ros_namespace": "/heap9", "design_id": design_id}
        assert c.post(f"/v1/sites/{site}/machines", json=body).status_code == 201
        assert _wait(lambda: len(got) >= 1)
        np.testing.assert_allclose(_local_origin_of_map(got[-1]), [20.4, 20.6], rtol=0, atol=1e-9)
        assert c.patch(f"/v1/sites/{site}", json={"local_origin": ORIGIN}).status_code == 200
    moved = 2683100.4 - 2683050.125
    assert _wait(lambda: abs(_local_origin_of_map(got[-1])[0] - moved) < 1e-9)
    assert got[-1].maps.map("desired_elevation").z_m[:, 0].tolist() == [49.5] * 4


def test_an_origin_moved_by_another_process_is_taken_at_the_next_revision(running, ros_site):
    from embank.service.storage import store

    server, maps, tfs, _, site = running
    design_id, _, _ = ros_site
    with server.app.state.ctx.db.write() as session:  # as a second service on the database
        store.set_site_local_origin(store.get_site(session, site), (2683090.0, 1247190.0, 0.0))
    with server.client(server.admin_token) as c:
        number = c.get(f"/v1/sites/{site}/designs/{design_id}").json()["latest_revision"] + 1
        ground = lv95_ground()
        z_m = ground.z_m.copy()
        z_m[:, 1:] += 0.25  # a new survey; column 0, outside PAD, kept for the other tests
        up = c.post(
            f"/v1/sites/{site}/surveys",
            content=map_json(ground.with_z(z_m)),
            headers={"Content-Type": "application/json"},
        )
        assert up.status_code == 201, up.text
        wait_revision(c, site, design_id, number)
    assert _wait(lambda: any(m.revision == number for m in maps))
    sent = next(m for m in maps if m.revision == number)
    np.testing.assert_allclose(_local_origin_of_map(sent), [10.4, 10.6], rtol=0, atol=1e-9)
    assert _wait(lambda: _translation(tfs) == ("epsg_2056", (2683090.0, 1247190.0, 0.0)))
