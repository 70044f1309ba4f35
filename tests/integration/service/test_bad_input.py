"""Every bad input of issue item 7: a 4xx problem+json naming the problem, and no partial row."""

from __future__ import annotations

import json

import httpx
import numpy as np
import pytest
from svc_helpers import FRAME, PAD, make_site, map_json, npy_bytes, ramp_map, start_server, upload

from embank.terrain.elevation_map import ElevationMap
from embank.terrain.frame import MapFrame

MAX_UPLOAD = 100_000
MAX_CELLS = 2_000


@pytest.fixture(scope="module")
def limited(tmp_path_factory):
    url = f"sqlite:///{tmp_path_factory.mktemp('limits') / 'limits.db'}"
    server = start_server(
        url, decode_workers=True, max_upload_bytes=MAX_UPLOAD, max_cells=MAX_CELLS
    )
    yield server
    server.stop()


@pytest.fixture()
def client(limited):
    with limited.client(limited.admin_token) as c:
        yield c


def assert_problem(r: httpx.Response, status: int, *words: str) -> dict:
    assert r.status_code == status, r.text
    assert r.headers["content-type"] == "application/problem+json"
    body = r.json()
    assert body["status"] == status and body["type"].startswith("https://") and body["title"]
    for word in words:
        assert word in body["detail"], body["detail"]
    return body


def survey_count(client, site: str) -> int:
    return len(client.get(f"/v1/sites/{site}/surveys").json())


def test_upload_over_the_size_limit_is_413(client, site_name):
    make_site(client, site_name)
    r = client.post(
        f"/v1/sites/{site_name}/surveys",
        content=b"0" * (MAX_UPLOAD + 1),
        headers={"Content-Type": "application/x-npy"},
    )
    assert_problem(r, 413, "exceeds the limit of 100,000 bytes")
    assert survey_count(client, site_name) == 0


def test_map_over_the_cell_limit_is_refused(client, site_name):
    make_site(client, site_name)
    big = dict(FRAME, rows=100, cols=100)
    body = json.dumps({"frame": big, "z_b64": ""})
    r = client.post(
        f"/v1/sites/{site_name}/surveys", content=body, headers={"Content-Type": "application/json"}
    )
    assert_problem(r, 422, "10,000 cells", "limit of 2,000")
    assert survey_count(client, site_name) == 0


def test_site_over_the_cell_limit_is_refused(client, site_name):
    r = client.post("/v1/sites", json={"name": site_name, "frame": dict(FRAME, rows=100, cols=100)})
    assert_problem(r, 422, "exceeds the limit")


def test_all_nan_map_is_refused(client, site_name):
    make_site(client, site_name)
    r = upload(client, site_name, ElevationMap.filled(MapFrame(**FRAME)))
    assert_problem(r, 422, "every cell is NaN")
    assert survey_count(client, site_name) == 0


def test_frame_that_misses_the_site_is_refused(client, site_name):
    make_site(client, site_name)
    far = ramp_map(dict(FRAME, origin_x_m=1000.0))
    assert_problem(upload(client, site_name, far), 422, "does not overlap the site")
    wrong_shape = client.post(
        f"/v1/sites/{site_name}/surveys",
        content=npy_bytes(np.zeros((3, 3), np.float32)),
        params={"format": "npy"},
    )
    assert_problem(wrong_shape, 422, "shape (3, 3)")
    assert survey_count(client, site_name) == 0


def test_survey_in_another_crs_is_reprojected(client, site_name):
    # A 50 m site in Swiss LV95 (EPSG:2056) and a survey of it in WGS 84 lon/lat.
    site_frame = {
        "origin_x_m": 2600000.0,
        "origin_y_m": 1200000.0,
        "resolution_m": 10.0,
        "rows": 5,
        "cols": 5,
    }
    make_site(client, site_name, dict(site_frame, crs="EPSG:2056"))
    lonlat = MapFrame(7.4380, 46.9505, 0.0001, 20, 20, "EPSG:4326")
    survey = ElevationMap.filled(lonlat, 512.0)
    r = upload(client, site_name, survey)
    assert r.status_code == 201, r.text
    assert r.json()["reprojected_from"] == "EPSG:4326"
    got = client.get(f"/v1/sites/{site_name}/surveys/{r.json()['id']}/map").json()
    from embank.schemas.maps import MapPayload

    on_site = MapPayload.model_validate(got).to_domain()
    assert on_site.frame.crs == "EPSG:2056"
    assert np.nanmax(np.abs(on_site.z_m - 512.0)) == 0.0


def test_survey_in_a_crs_that_cannot_be_reprojected_is_refused(client, site_name):
    make_site(
        client, site_name, dict(FRAME, origin_x_m=2600000.0, origin_y_m=1200000.0, crs="EPSG:2056")
    )
    mars = ramp_map(dict(FRAME, crs="IAU_2015:49900"))
    assert_problem(upload(client, site_name, mars), 422, "cannot be reprojected", "IAU_2015:49900")
    nonsense = ramp_map(dict(FRAME, crs="EPSG:999999"))
    assert_problem(upload(client, site_name, nonsense), 422, "not understood")
    assert survey_count(client, site_name) == 0


@pytest.mark.parametrize(
    ("content_type", "body", "words"),
    [
        ("application/json", b"{not json", ("malformed",)),
        ("application/json", json.dumps({"frame": FRAME, "z_b64": "AAAA"}).encode(), ("needs 80",)),
        ("application/json", json.dumps({"frame": FRAME, "z_b64": "%%%"}).encode(), ("base64",)),
        ("application/x-npy", b"\x93NUMPY garbage", ("npy",)),
        ("image/tiff", b"II*\x00 not really a tiff", ("tif",)),
        ("application/vnd.laszip", b"LASF but not really", ("laz", "point cloud")),
        ("application/x-ply", b"ply\nformat nonsense\n", ("ply", "point cloud")),
    ],
)
def test_malformed_files_are_refused(client, site_name, content_type, body, words):
    make_site(client, site_name)
    r = client.post(
        f"/v1/sites/{site_name}/surveys", content=body, headers={"Content-Type": content_type}
    )
    assert_problem(r, 422, *words)
    assert survey_count(client, site_name) == 0


def test_unknown_upload_type_is_415(client, site_name):
    make_site(client, site_name)
    r = client.post(
        f"/v1/sites/{site_name}/surveys", content=b"x", headers={"Content-Type": "text/csv"}
    )
    assert_problem(r, 415, "text/csv")


def test_design_that_cannot_balance_is_refused_and_not_stored(client, site_name):
    make_site(client, site_name)
    upload(client, site_name, ramp_map())
    r = client.post(
        f"/v1/sites/{site_name}/designs",
        json={"name": "x", "spec": {"pad": PAD, "impossible": True}},
    )
    assert_problem(r, 422, "cannot balance", "+5.000 m3")
    bad_spec = client.post(
        f"/v1/sites/{site_name}/designs", json={"name": "x", "spec": {"pad": {"min_x_m": 0}}}
    )
    assert_problem(bad_spec, 422, "pad.min_y_m")
    assert client.get(f"/v1/sites/{site_name}/designs").json() == []


def test_missing_revision_site_design_and_route_are_404(client, site_name):
    make_site(client, site_name)
    upload(client, site_name, ramp_map())
    design = client.post(
        f"/v1/sites/{site_name}/designs", json={"name": "x", "spec": {"pad": PAD}}
    ).json()
    assert_problem(
        client.get(f"/v1/sites/{site_name}/designs/{design['id']}/revisions/7"),
        404,
        "no revision 7",
    )
    assert_problem(client.get(f"/v1/sites/{site_name}/designs/999999"), 404, "design 999999")
    assert_problem(client.get("/v1/sites/no-such-site"), 404, "no-such-site")
    assert_problem(client.get("/v1/nothing-here"), 404, "no route")
    assert_problem(client.delete(f"/v1/sites/{site_name}"), 405, "DELETE")


def test_request_validation_errors_are_problem_json(client, site_name):
    body = assert_problem(
        client.post("/v1/sites", json={"name": "bad name!", "frame": FRAME}), 422, "name"
    )
    assert body["errors"][0]["loc"] == ["body", "name"]
    assert_problem(client.get("/v1/sites/x/designs/not-a-number"), 422, "design_id")
    assert_problem(client.get("/v1/sites/x/surveys", params={"limit": 0}), 422, "limit")


def test_idempotency_key_stores_a_retried_upload_once(client, site_name):
    make_site(client, site_name)
    body, headers = (
        map_json(ramp_map()),
        {"Content-Type": "application/json", "Idempotency-Key": "upload-1"},
    )
    first = client.post(f"/v1/sites/{site_name}/surveys", content=body, headers=headers)
    again = client.post(f"/v1/sites/{site_name}/surveys", content=body, headers=headers)
    assert first.status_code == 201 and again.status_code == 200
    assert again.headers["idempotent-replayed"] == "true"
    assert again.json()["id"] == first.json()["id"]
    other = client.post(
        f"/v1/sites/{site_name}/surveys", content=map_json(ramp_map(offset_m=1)), headers=headers
    )
    assert_problem(other, 422, "different upload")
    assert survey_count(client, site_name) == 1


def test_any_declared_body_over_the_limit_is_413_before_it_is_read(client, site_name):
    big = json.dumps({"name": "x", "spec": {"pad": PAD, "padding": "x" * MAX_UPLOAD}})
    r = client.post(
        f"/v1/sites/{site_name}/designs", content=big, headers={"Content-Type": "application/json"}
    )
    assert_problem(r, 413, "exceeds the limit of 100,000 bytes")


def test_a_chunked_upload_over_the_limit_is_413_as_it_streams(limited, client, site_name):
    make_site(client, site_name)
    chunks = (b"0" * 40_000 for _ in range(4))  # no Content-Length: sent chunked
    # over the socket: the chunks reach the app one by one (in process they arrive as one)
    headers = {"Authorization": f"Bearer {limited.admin_token}"}
    with httpx.Client(base_url=limited.url, headers=headers, timeout=30) as chunked:
        r = chunked.post(
            f"/v1/sites/{site_name}/surveys",
            content=chunks,
            headers={"Content-Type": "application/x-npy"},
        )
    assert_problem(r, 413, "exceeds the limit of 100,000 bytes")
    assert survey_count(client, site_name) == 0
