"""GET .../compare: two revisions or two surveys, their volumes checked against numpy on the
downloaded maps and against a known prism, the PNG decoded, the GeoTIFF read back with
rasterio; on SQLite and PostgreSQL."""

from __future__ import annotations

import io
import uuid

import numpy as np
import pytest
from svc_helpers import map_json, wait_revision

from embank.terrain.elevation_map import ElevationMap
from embank.terrain.frame import MapFrame

pytestmark = pytest.mark.both_databases

LV95 = {
    "origin_x_m": 2683100.0,
    "origin_y_m": 1247200.0,
    "resolution_m": 1.0,
    "rows": 6,
    "cols": 8,
    "crs": "EPSG:2056",
}
PAD = {"min_x_m": 2683101.0, "min_y_m": 1247201.0, "max_x_m": 2683104.0, "max_y_m": 1247205.0}
PRISM = (slice(2, 4), slice(4, 8))  # 8 cells of 1 m2 raised 0.5 m: 4 m3 of fill


def _ground() -> np.ndarray:
    x = np.arange(8.0)[None, :].repeat(6, 0)
    return 450.0 + 0.25 * x


def _later() -> np.ndarray:
    """The ground with PRISM raised 0.5 m and cell (5, 0) unknown."""
    z = _ground()
    z[PRISM] += 0.5
    z[5, 0] = np.nan
    return z


@pytest.fixture(scope="module")
def built(server):
    """A site with two surveys and a design with a revision on each of them."""
    name = f"cmp-{uuid.uuid4().hex[:8]}"
    with server.client(server.admin_token) as c:
        assert c.post("/v1/sites", json={"name": name, "frame": LV95}).status_code == 201
        frame = MapFrame(**LV95)
        surveys = [_upload(c, name, ElevationMap(frame, z)) for z in (_ground(),)]
        design = c.post(f"/v1/sites/{name}/designs", json={"name": "d", "spec": {"pad": PAD}})
        assert design.status_code == 201, design.text
        design_id = design.json()["id"]
        wait_revision(c, name, design_id, 1)
        surveys.append(_upload(c, name, ElevationMap(frame, _later())))
        wait_revision(c, name, design_id, 2)
        viewer = c.post("/v1/tokens", json={"role": "viewer", "sites": [name]}).json()["token"]
    return {"site": name, "design": design_id, "surveys": surveys, "viewer": viewer}


def _upload(client, site: str, elevation: ElevationMap) -> int:
    r = client.post(
        f"/v1/sites/{site}/surveys",
        content=map_json(elevation),
        headers={"Content-Type": "application/json"},
    )
    assert r.status_code == 201, r.text
    return r.json()["id"]


@pytest.fixture()
def viewer(server, built):
    with server.client(built["viewer"]) as c:
        yield c


def _npy(client, path: str) -> np.ndarray:
    r = client.get(path, params={"format": "npy"})
    assert r.status_code == 200, r.text
    return np.load(io.BytesIO(r.content)).astype(np.float64)


def _volumes(dz: np.ndarray) -> tuple[float, float, int]:
    """(cut, fill, known cells) of a difference of 1 m2 cells, computed here."""
    known = np.isfinite(dz)
    return float(-dz[known & (dz < 0)].sum()), float(dz[known & (dz > 0)].sum()), int(known.sum())


def test_two_surveys_differ_by_the_prism(viewer, built):
    first, second = built["surveys"]
    r = viewer.get(
        f"/v1/sites/{built['site']}/surveys/compare", params={"from": first, "to": second}
    )
    assert r.status_code == 200, r.text
    body = r.json()
    assert (body["cut_m3"], body["fill_m3"], body["net_m3"]) == (0.0, 4.0, 4.0)
    assert (body["known_cells"], body["cells"], body["cell_area_m2"]) == (47, 48, 1.0)
    assert body["from"]["id"] == first and body["to"]["id"] == second
    back = viewer.get(
        f"/v1/sites/{built['site']}/surveys/compare", params={"from": second, "to": first}
    ).json()
    assert (back["cut_m3"], back["fill_m3"], back["net_m3"]) == (4.0, 0.0, -4.0)


def test_two_revisions_give_the_volumes_numpy_finds_and_their_errors_by_part(viewer, built):
    site, design = built["site"], built["design"]
    base = f"/v1/sites/{site}/designs/{design}"
    desired = [_npy(viewer, f"{base}/revisions/{n}/desired") for n in (1, 2)]
    cut, fill, known = _volumes(desired[1] - desired[0])
    # the prism lies outside the pad, where the desired surface follows the fused survey
    assert (cut, fill, known) == (0.0, 4.0, 48)
    r = viewer.get(f"{base}/compare", params={"from": 1, "to": 2})
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["cut_m3"] == pytest.approx(cut, abs=1e-9)
    assert body["fill_m3"] == pytest.approx(fill, abs=1e-9)
    assert body["net_m3"] == pytest.approx(fill - cut, abs=1e-9)
    assert body["known_cells"] == known and body["design_id"] == design
    for key, n in (("from", 1), ("to", 2)):
        stored = viewer.get(f"{base}/revisions/{n}").json()
        assert body[key]["number"] == n
        assert body[key]["mean_error_by_part_m"] == stored["mean_error_by_part_m"]
        assert body[key]["mean_error_m"] == stored["mean_error_m"]
    same = viewer.get(f"{base}/compare", params={"from": 2, "to": 2}).json()
    assert (same["cut_m3"], same["fill_m3"], same["known_cells"]) == (0.0, 0.0, 48)


def test_the_difference_geotiff_reads_back_with_the_sites_grid(viewer, built):
    import rasterio
    from rasterio.transform import Affine

    site, (first, second) = built["site"], built["surveys"]
    r = viewer.get(
        f"/v1/sites/{site}/surveys/compare", params={"from": first, "to": second, "format": "tif"}
    )
    assert r.status_code == 200 and r.headers["content-type"] == "image/tiff"
    assert (
        f'filename="{site}-survey{first}-survey{second}-compare.tif"'
        in (r.headers["content-disposition"])
    )
    expected = _npy(viewer, f"/v1/sites/{site}/surveys/{second}/map") - _npy(
        viewer, f"/v1/sites/{site}/surveys/{first}/map"
    )
    with rasterio.MemoryFile(r.content) as f, f.open() as src:
        assert src.transform == Affine(1.0, 0.0, 2683100.0, 0.0, -1.0, 1247206.0)
        assert src.crs.to_epsg() == 2056 and src.dtypes == ("float32",)
        dz = src.read(1, masked=True).filled(np.nan)[::-1]  # row 0 of the file is north
    np.testing.assert_array_equal(np.isnan(dz), np.isnan(expected))
    np.testing.assert_allclose(dz[np.isfinite(dz)], expected[np.isfinite(expected)], atol=1e-6)
    cut, fill, known = _volumes(dz.astype(np.float64))
    assert (cut, fill, known) == (0.0, 4.0, 47)


def test_the_difference_png_decodes(viewer, built):
    from PIL import Image

    base = f"/v1/sites/{built['site']}/designs/{built['design']}"
    r = viewer.get(f"{base}/compare", params={"from": 1, "to": 2, "format": "png"})
    assert r.status_code == 200 and r.headers["content-type"] == "image/png"
    image = Image.open(io.BytesIO(r.content))
    assert image.format == "PNG" and image.width > 300 and image.height > 200


@pytest.mark.parametrize(
    ("path", "params", "words"),
    [
        ("designs/{design}/compare", {"from": 1, "to": 9}, "has no revision 9 (latest is 2)"),
        ("designs/{design}/compare", {"from": 7, "to": 1}, "has no revision 7"),
        ("designs/999999/compare", {"from": 1, "to": 1}, "design 999999 does not exist"),
        ("surveys/compare", {"from": 999998, "to": 999999}, "survey 999998 does not exist"),
    ],
)
def test_a_missing_state_is_a_404_naming_it(viewer, built, path, params, words):
    url = f"/v1/sites/{built['site']}/" + path.format(design=built["design"])
    r = viewer.get(url, params=params)
    assert r.status_code == 404, r.text
    assert r.headers["content-type"].startswith("application/problem+json")
    assert words in r.json()["detail"]


def test_bad_queries_are_refused_by_name(viewer, built):
    url = f"/v1/sites/{built['site']}/surveys/compare"
    r = viewer.get(url, params={"from": built["surveys"][0]})
    assert r.status_code == 422 and "to" in r.text
    r = viewer.get(url, params={"from": 1, "to": 2, "format": "obj"})
    assert r.status_code in (406, 422) and "format" in r.text


def test_a_token_of_another_site_may_not_compare(server, built):
    with server.client(server.admin_token) as c:
        other = c.post("/v1/tokens", json={"role": "viewer", "sites": ["elsewhere"]}).json()
    first, second = built["surveys"]
    with server.client(other["token"]) as c:
        r = c.get(
            f"/v1/sites/{built['site']}/surveys/compare", params={"from": first, "to": second}
        )
    assert r.status_code == 403, r.text


def test_the_pictures_are_bounded_as_exports_and_the_volumes_are_not(tmp_path):
    from svc_helpers import start_server

    running = start_server(f"sqlite:///{tmp_path / 'c.db'}", export_max_bytes={"viewer": 300})
    try:
        with running.client(running.admin_token) as admin:
            assert admin.post("/v1/sites", json={"name": "small", "frame": LV95}).status_code == 201
            frame = MapFrame(**LV95)
            ids = [_upload(admin, "small", ElevationMap(frame, z)) for z in (_ground(), _later())]
            token = admin.post("/v1/tokens", json={"role": "viewer", "sites": ["small"]}).json()
        url, params = "/v1/sites/small/surveys/compare", {"from": ids[0], "to": ids[1]}
        with running.client(token["token"]) as viewer:
            for fmt in ("png", "tif"):
                r = viewer.get(url, params={**params, "format": fmt})
                assert r.status_code == 413, r.text
                detail = r.json()["detail"]
                assert detail.startswith(f"a {fmt} export of 48 cells makes about ")
                assert detail.endswith(
                    "over the limit of 300 bytes for role 'viewer' (export_max_bytes)"
                )
            assert viewer.get(url, params=params).json()["fill_m3"] == 4.0
        with running.client(running.admin_token) as admin:  # no limit for an admin here
            assert admin.get(url, params={**params, "format": "tif"}).status_code == 200
    finally:
        running.stop()
