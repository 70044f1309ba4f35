"""A site's local origin is a setting of the site: set at creation and by PATCH, checked, kept
on both databases, and what the mesh downloads and their sidecar measure from."""

from __future__ import annotations

import numpy as np
import pytest
from svc_helpers import map_json, wait_revision

from embank.terrain.elevation_map import ElevationMap
from embank.terrain.frame import MapFrame

pytestmark = pytest.mark.both_databases

# an LV95 grid whose corner is not on whole metres: the default origin rounds it down
LV95 = {
    "origin_x_m": 2683100.4,
    "origin_y_m": 1247200.6,
    "resolution_m": 1.0,
    "rows": 4,
    "cols": 5,
    "crs": "EPSG:2056",
}
PAD = {"min_x_m": 2683101.0, "min_y_m": 1247201.0, "max_x_m": 2683104.0, "max_y_m": 1247204.0}
ORIGIN = {"x_m": 2683050.125, "y_m": 1247150.3, "z_m": 400.5}  # 0.3: no binary fraction


def lv95_ground() -> ElevationMap:
    """z = 450 + col / 4 on LV95: column 0 lies outside PAD, at 450 m."""
    return ElevationMap(MapFrame(**LV95), 450.0 + 0.25 * np.arange(5.0)[None, :].repeat(4, 0))


def _site(client, name: str, origin: dict | None = None) -> dict:
    body = {"name": name, "frame": LV95, **({} if origin is None else {"local_origin": origin})}
    r = client.post("/v1/sites", json=body)
    assert r.status_code == 201, r.text
    return r.json()


def test_the_default_local_origin_is_the_grid_corner_rounded_down(admin, site_name):
    created = _site(admin, site_name)
    default = {"x_m": 2683100.0, "y_m": 1247200.0, "z_m": 0.0}
    assert created["local_origin"] == default and created["local_origin_default"] is True
    assert admin.get(f"/v1/sites/{site_name}").json()["local_origin"] == default


def test_the_local_origin_round_trips_through_create_patch_and_reset(admin, site_name):
    assert _site(admin, site_name, ORIGIN)["local_origin"] == ORIGIN
    got = admin.get(f"/v1/sites/{site_name}").json()
    assert got["local_origin"] == ORIGIN and got["local_origin_default"] is False
    listed = [s for s in admin.get("/v1/sites").json() if s["name"] == site_name]
    assert listed[0]["local_origin"] == ORIGIN
    moved = {"x_m": 2683000.0, "y_m": 1247000.0}  # z left out: 0
    r = admin.patch(f"/v1/sites/{site_name}", json={"local_origin": moved})
    assert r.status_code == 200, r.text
    assert r.json()["local_origin"] == {**moved, "z_m": 0.0}
    assert admin.get(f"/v1/sites/{site_name}").json()["local_origin"] == {**moved, "z_m": 0.0}
    reset = admin.patch(f"/v1/sites/{site_name}", json={"local_origin": None}).json()
    assert reset["local_origin"] == {"x_m": 2683100.0, "y_m": 1247200.0, "z_m": 0.0}
    assert reset["local_origin_default"] is True


@pytest.mark.parametrize(
    ("origin", "words"),
    [
        ({"x_m": 2e7, "y_m": 1247000.0}, "less than or equal to 10000000"),
        ({"x_m": 0.0, "y_m": 0.0}, "outside the area of use of EPSG:2056"),
        ({"x_m": 2683000.0}, "y_m"),
    ],
)
def test_a_bad_local_origin_is_refused_by_name_and_nothing_changes(admin, site_name, origin, words):
    _site(admin, site_name)
    for r in (
        admin.patch(f"/v1/sites/{site_name}", json={"local_origin": origin}),
        admin.post(
            "/v1/sites", json={"name": site_name + "b", "frame": LV95, "local_origin": origin}
        ),
    ):
        assert r.status_code == 422, r.text
        assert r.headers["content-type"].startswith("application/problem+json")
        assert "local_origin" in r.text and words in r.text
    assert admin.get(f"/v1/sites/{site_name}").json()["local_origin_default"] is True
    assert admin.get(f"/v1/sites/{site_name}b").status_code == 404


def test_only_admins_and_designers_move_the_origin(server, admin, site_name):
    _site(admin, site_name)
    for role, status in (("viewer", 403), ("excavator", 403), ("designer", 200)):
        token = admin.post("/v1/tokens", json={"role": role, "sites": [site_name]}).json()
        with server.client(token["token"]) as c:
            r = c.patch(f"/v1/sites/{site_name}", json={"local_origin": ORIGIN})
        assert r.status_code == status, (role, r.text)
    assert admin.patch("/v1/sites/no-such-site", json={"local_origin": None}).status_code == 404


def test_the_offset_sidecar_follows_the_sites_origin(admin, site_name):
    _site(admin, site_name, ORIGIN)
    r = admin.post(
        f"/v1/sites/{site_name}/surveys",
        content=map_json(lv95_ground()),
        headers={"Content-Type": "application/json"},
    )
    assert r.status_code == 201, r.text
    design = admin.post(
        f"/v1/sites/{site_name}/designs", json={"name": "d", "spec": {"pad": PAD}}
    ).json()
    wait_revision(admin, site_name, design["id"], 1)
    offset = f"/v1/sites/{site_name}/designs/{design['id']}/revisions/1/desired/offset"
    sidecar = admin.get(offset).json()
    assert sidecar["offset_m"] == [2683050.125, 1247150.3, 400.5]
    assert sidecar["file"].endswith("-desired-E2683050.125-N1247150.3-Z400.5.stl")
    admin.patch(f"/v1/sites/{site_name}", json={"local_origin": {"x_m": 2683000, "y_m": 1247000}})
    sidecar = admin.get(offset).json()
    assert sidecar["offset_m"] == [2683000.0, 1247000.0, 0.0]
    assert sidecar["file"].endswith("-desired-E2683000-N1247000.stl")
    assert admin.get(offset, params={"format": "obj"}).json()["offset_m"] == [0.0, 0.0, 0.0]
