"""The Survey component: a Rhino point cloud of 2 M points (or meshes) sent as Hops sends
geometry, decoded in the decode workers and gridded into the same map as the same points
uploaded as LAZ; its body limit is its own, by path or by the /solve pointer."""

from __future__ import annotations

import io
import time

import numpy as np
import pytest
import rhino3dm
from hostile_files import las_bytes
from svc_helpers import PAD, start_server, wait_revision

from embank.schemas.hops import read_outputs, solve_request
from embank.service.http.limits import body_limit
from embank.service.settings import Settings

pytestmark = pytest.mark.xdist_group("hops-survey")
FRAME = {"origin_x_m": 0.0, "origin_y_m": 0.0, "resolution_m": 0.5, "rows": 100, "cols": 100}
BLOCK_M = 5.0  # the base block of points, copied on a 10 x 10 grid over the 50 x 50 m site
BLOCK_POINTS = 20_000  # 200 a cell
RAMP = 0.02  # height [m] a metre east


@pytest.fixture(scope="module")
def hops(tmp_path_factory):
    server = start_server(
        f"sqlite:///{tmp_path_factory.mktemp('hops-survey') / 'h.db'}", decode_workers=True
    )
    admin = server.client(server.admin_token)
    for name in ("rhino", "laz", "mesh", "points"):
        made = admin.post("/v1/sites", json={"name": name, "frame": FRAME})
        assert made.status_code == 201, made.text
    yield {"server": server, "admin": admin}
    admin.close()
    server.stop()


def _block() -> np.ndarray:
    """(BLOCK_POINTS, 3) points of one block in mm steps, each 0.05 m or more inside its
    cell (no point near a cell edge, where two float sums could fall in two cells)."""
    rng = np.random.default_rng(29)
    cells = rng.integers(0, int(BLOCK_M / 0.5), size=(BLOCK_POINTS, 2))
    inside = rng.uniform(0.05, 0.45, size=(BLOCK_POINTS, 2))
    xy = np.round(cells * 0.5 + inside, 3)
    return np.column_stack([xy, np.round(1.0 + rng.uniform(-0.01, 0.01, BLOCK_POINTS), 3)])


def _offsets() -> list[tuple[float, float, float]]:
    steps = np.arange(10) * BLOCK_M
    return [(dx, dy, RAMP * dx) for dy in steps for dx in steps]


def _map(admin, site: str, survey: int) -> np.ndarray:
    r = admin.get(f"/v1/sites/{site}/surveys/{survey}/map", params={"format": "npy"})
    assert r.status_code == 200, r.text
    return np.load(io.BytesIO(r.content))


@pytest.mark.slow  # about 10 s (a 64 MB body, a 2 M-point LAZ): in the suite all the same
def test_a_2m_point_rhino_cloud_grids_to_the_map_of_the_same_laz(hops, tmp_path):
    admin = hops["admin"]
    block = _block()
    xyz = np.concatenate([block + offset for offset in _offsets()])
    assert len(xyz) == 2_000_000
    laz = las_bytes(tmp_path, xyz, suffix=".laz", point_format=6)
    up = admin.post("/v1/sites/laz/surveys", content=laz, params={"format": "laz"})
    assert up.status_code == 201, up.text
    started = time.perf_counter()
    base = rhino3dm.PointCloud([rhino3dm.Point3d(*p) for p in (block * 1000).tolist()])
    cloud = rhino3dm.PointCloud()
    for dx, dy, dz in _offsets():  # in millimetres, as a millimetre document sends it
        copy = base.Duplicate()
        copy.Translate(rhino3dm.Vector3d(dx * 1000, dy * 1000, dz * 1000))
        cloud.Merge(copy)
    assert cloud.Count == 2_000_000
    body = solve_request(
        "hops/survey", {"site": ("Text", ["rhino"]), "geometry": ("Geometry", [cloud.Encode()])}
    ) | {"modelunits": "Millimeters"}
    encoded = time.perf_counter() - started
    solved = admin.post("/solve", json=body)  # Hops' way: the component in the pointer
    assert solved.status_code == 200, solved.text[:500]
    answer = solved.json()
    assert not answer.get("errors"), answer["errors"]
    out = read_outputs(answer)
    rhino_map, laz_map = _map(admin, "rhino", out["survey"][0]), _map(admin, "laz", up.json()["id"])
    assert np.isfinite(laz_map).all()  # 200 points in every cell
    np.testing.assert_allclose(rhino_map, laz_map, rtol=0, atol=1e-6)
    assert out["valid_share"] == [1.0]
    print(f"encode {encoded:.1f} s, solve {time.perf_counter() - started - encoded:.1f} s")
    # a design on the site makes its revision 1 on that survey, as on any other
    made = admin.post("/v1/sites/rhino/designs", json={"name": "on-rhino", "spec": {"pad": PAD}})
    assert made.status_code == 201, made.text
    first = wait_revision(admin, "rhino", made.json()["id"], 1)
    assert first["survey_id"] == out["survey"][0]


def test_a_mesh_in_feet_grids_as_its_vertices_in_metres(hops):
    admin = hops["admin"]
    x, y = np.meshgrid(np.arange(100) * 0.5 + 0.25, np.arange(100) * 0.5 + 0.25)
    xyz = np.column_stack([x.ravel(), y.ravel(), 1.0 + RAMP * x.ravel()])
    mesh = rhino3dm.Mesh()
    for px, py, pz in (xyz / 0.3048).tolist():
        mesh.Vertices.Add(px, py, pz)
    inputs = {"site": ("Text", ["mesh"]), "geometry": ("Geometry", [mesh.Encode()])}
    out = read_outputs(
        admin.post(
            "/hops/survey", json=solve_request("hops/survey", inputs) | {"modelunits": "Feet"}
        ).json()
    )
    points = {"site": ("Text", ["points"]), "points": ("Point", xyz.tolist())}
    by_points = read_outputs(
        admin.post("/solve", json=solve_request("hops/upload_survey", points)).json()
    )
    np.testing.assert_allclose(
        _map(admin, "mesh", out["survey"][0]),
        _map(admin, "points", by_points["survey"][0]),
        atol=1e-5,
    )


def test_what_is_no_mesh_or_cloud_is_a_hops_error_naming_the_item(hops):
    curve = rhino3dm.LineCurve(rhino3dm.Point3d(0, 0, 0), rhino3dm.Point3d(1, 1, 0))
    inputs = {"site": ("Text", ["mesh"]), "geometry": ("Geometry", [curve.Encode()])}
    answer = hops["admin"].post("/solve", json=solve_request("hops/survey", inputs)).json()
    assert "survey item 0 is LineCurve, not a Rhino Mesh or PointCloud" in answer["errors"][0]


def test_the_survey_has_its_own_body_limit_by_path_and_by_pointer(hops):
    settings = Settings()
    survey, solve = settings.hops_survey_max_bytes, settings.hops_max_bytes
    assert survey > solve
    assert body_limit(settings, "POST", "/hops/survey").max_bytes == survey
    assert body_limit(settings, "POST", "/solve", "hops/survey").max_bytes == survey
    assert body_limit(settings, "POST", "/solve", "http://h:8000/hops/survey?x").max_bytes == survey
    assert body_limit(settings, "POST", "/solve", "hops/embankment").max_bytes == solve
    assert body_limit(settings, "POST", "/solve").max_bytes == solve
    padding = b" " * (solve + 1)
    big = b'{"pointer": "hops/embankment", "values": []' + padding + b"}"
    refused = hops["admin"].post(
        "/solve", content=big, headers={"Content-Type": "application/json"}
    )
    assert refused.status_code == 413
    assert "for a Hops solve (hops_max_bytes)" in refused.json()["errors"][0]
