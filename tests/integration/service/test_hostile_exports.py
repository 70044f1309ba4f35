"""Exports made once and streamed from the cache, bounded per role and format; upload limits
per role; the decode deadline; the start-up sweep of partial export files."""

from __future__ import annotations

import httpx
import pytest
from svc_helpers import PAD, make_site, ramp_map, start_server, upload
from svc_standin_engine import ExportingStandinEngine

from embank.terrain.io.las import write_las


@pytest.fixture()
def exports_server(tmp_path, sqlite_url):
    cache = tmp_path / "exports"
    cache.mkdir()
    (cache / "abc.landxml.999.dead.part").write_bytes(b"half an export")
    running = start_server(
        sqlite_url,
        decode_workers=True,
        design_engine="svc_standin_engine:ExportingStandinEngine",
        export_cache_dir=str(cache),
        export_max_cells={"viewer": 10, "designer": 100, "designer:stl": 10},
        role_max_points={"excavator": 3},
    )
    running.cache = cache
    yield running
    running.stop()


def _as(server, admin, role: str, sites: list[str]) -> httpx.Client:
    token = admin.post("/v1/tokens", json={"role": role, "sites": sites}).json()["token"]
    return server.client(token)


def _design(admin, site: str) -> str:
    make_site(admin, site)
    assert upload(admin, site, ramp_map()).status_code == 201
    r = admin.post(f"/v1/sites/{site}/designs", json={"name": "pad", "spec": {"pad": PAD}})
    assert r.status_code == 201, r.text
    return f"/v1/sites/{site}/designs/{r.json()['id']}/revisions/1/desired"


def test_partial_export_files_are_swept_at_start_up(exports_server):
    assert list(exports_server.cache.glob("*.part")) == []


def test_mesh_exports_are_bounded_per_role_and_format(exports_server, site_name):
    with exports_server.client(exports_server.admin_token) as admin:
        desired = _design(admin, site_name)
        with _as(exports_server, admin, "viewer", [site_name]) as viewer:
            r = viewer.get(desired, params={"format": "obj"})
            assert r.status_code == 413
            assert r.json()["detail"] == (
                "a obj export of 20 cells is over the limit of 10 cells for role 'viewer' "
                "(export_max_cells); the map itself is offered as format=tif or npy"
            )
            assert viewer.get(desired, params={"format": "tif"}).status_code == 200
        with _as(exports_server, admin, "designer", [site_name]) as designer:
            assert designer.get(desired, params={"format": "obj"}).status_code == 200
            r = designer.get(desired, params={"format": "stl"})
            assert r.status_code == 413 and "limit of 10 cells for role 'designer'" in r.text
        assert admin.get(desired, params={"format": "stl"}).status_code == 200  # no admin limit


def test_an_export_is_made_once_then_streamed_from_the_cache(exports_server, site_name):
    with exports_server.client(exports_server.admin_token) as admin:
        desired = _design(admin, site_name)
        made = ExportingStandinEngine.made
        first = admin.get(desired, params={"format": "landxml"})
        assert first.status_code == 200, first.text
        files = list(exports_server.cache.glob("*.landxml"))
        inode = [f.stat().st_ino for f in files]
        second = admin.get(desired, params={"format": "landxml"})
        assert second.content == first.content
        assert int(second.headers["content-length"]) == len(first.content)
        assert second.headers["etag"] == first.headers["etag"]
        assert ExportingStandinEngine.made == made + 1
        assert [f.stat().st_ino for f in exports_server.cache.glob("*.landxml")] == inode
        assert any(f.read_bytes() == first.content for f in files)


def test_upload_point_limits_are_per_role(exports_server, site_name, tmp_path):
    points = [[0.2, 0.2, 1.0], [0.4, 0.2, 1.0], [0.2, 0.4, 1.0], [0.4, 0.4, 1.0]]  # one cell
    data = write_las(tmp_path / "c.las", points).read_bytes()
    with exports_server.client(exports_server.admin_token) as admin:
        make_site(admin, site_name)
        with _as(exports_server, admin, "excavator", [site_name]) as digger:
            r = digger.post(
                f"/v1/sites/{site_name}/surveys", content=data, params={"format": "las"}
            )
            assert r.status_code == 422
            assert r.json()["detail"] == (
                "the las point cloud is not usable: the las upload claims 4 points, over the "
                "limit of 3 points"
            )
        r = admin.post(f"/v1/sites/{site_name}/surveys", content=data, params={"format": "las"})
        assert r.status_code == 201, r.text


def test_gridding_stops_at_the_decode_deadline(tmp_path, site_name):
    running = start_server(
        f"sqlite:///{tmp_path / 'deadline.db'}", decode_workers=True, decode_timeout_s=1e-9
    )
    points = [[x + 0.5, y + 0.5, 1.0] for x in range(5) for y in range(4)]
    data = write_las(tmp_path / "c.las", points).read_bytes()
    try:
        with running.client(running.admin_token) as admin:
            make_site(admin, site_name)
            r = admin.post(f"/v1/sites/{site_name}/surveys", content=data, params={"format": "las"})
            assert r.status_code == 422
            assert r.json()["detail"] == (
                "gridding the las upload took longer than the limit of 1e-09 s (decode_timeout_s)"
            )
            assert admin.get(f"/v1/sites/{site_name}/surveys").json() == []
    finally:
        running.stop()
