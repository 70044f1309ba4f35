"""Hops components served by the service: the requests Grasshopper sends (the metadata GET
and a solve POST with its data tree), the geometry decoded with rhino3dm."""

from __future__ import annotations

import json
from importlib.resources import files

import numpy as np
import pytest
import rhino3dm
from svc_helpers import start_server

from embank.schemas.hops import read_outputs, solve_request
from embank.terrain.io import map_from_bytes

# one pytest-xdist worker runs the module (--dist loadgroup): its module fixtures are made once
pytestmark = pytest.mark.xdist_group("hops")
SITE_TIF = files("embank.examples").joinpath("site.tif").read_bytes()
SPEC = json.loads(files("embank.examples").joinpath("s-curve.json").read_text())
FRAME = {"origin_x_m": 0.0, "origin_y_m": 0.0, "resolution_m": 0.2, "rows": 150, "cols": 180}
LINE = SPEC["design_line"]["points"]
# what Grasshopper's Hops component puts around the inputs of a solve
GH_FIELDS = {
    "absolutetolerance": 0.001,
    "angletolerance": 1.0,
    "modelunits": "Meters",
    "dataversion": 8,
    "cachesolve": False,
}


@pytest.fixture(scope="module")
def hops(tmp_path_factory):
    server = start_server(
        f"sqlite:///{tmp_path_factory.mktemp('hops') / 'h.db'}",
        decode_workers=True,
        design_engine="embank.service.pipeline.engine:DesignPackageEngine",
    )
    admin = server.client(server.admin_token)
    assert admin.post("/v1/sites", json={"name": "gh", "frame": FRAME}).status_code == 201
    up = admin.post(
        "/v1/sites/gh/surveys", content=SITE_TIF, headers={"Content-Type": "image/tiff"}
    )
    assert up.status_code == 201, up.text
    design = admin.post("/v1/sites/gh/designs", json=SPEC).json()
    viewer = admin.post("/v1/tokens", json={"role": "viewer", "sites": ["gh"]}).json()["token"]
    # Grasshopper sends no Authorization header: the token goes in as an input
    plain = server.client()
    yield {"server": server, "admin": admin, "plain": plain, "design": design, "viewer": viewer}
    plain.close()
    admin.close()
    server.stop()


def _solve(client, pointer: str, inputs: dict) -> dict:
    body = solve_request(pointer, inputs) | GH_FIELDS
    r = client.post("/solve", json=body)
    assert r.status_code == 200, r.text
    answer = r.json()
    assert not answer.get("errors"), answer["errors"]
    return answer


def _mesh(data) -> rhino3dm.Mesh:
    mesh = rhino3dm.CommonObject.Decode(data)
    assert isinstance(mesh, rhino3dm.Mesh)
    return mesh


def test_the_metadata_hops_reads(hops):
    meta = hops["plain"].get("/hops/embankment").json()
    assert meta["Uri"] == "/hops/embankment" and meta["Name"] == "Embankment"
    assert [p["Name"] for p in meta["Inputs"]] == [
        "token", "site", "points", "design", "survey", "swale_depth", "swale_width",
        "side_slope", "front_slope", "crest_height", "crest_width", "back_slope", "step",
    ]  # fmt: skip
    points = meta["Inputs"][2]
    assert (points["ParamType"], points["ResultType"], points["AtMost"]) == (
        "Point",
        "Rhino.Geometry.Point3d",
        2147483647,
    )
    assert [p["Name"] for p in meta["Outputs"]] == [
        "mesh", "cut", "fill", "free_value", "parts", "part_names",
    ]  # fmt: skip
    names = [c["Name"] for c in hops["plain"].get("/hops").json()]
    assert names == ["Embankment", "Upload survey", "Latest revision"]


def test_embankment_solve_gives_the_previews_design_as_rhino_meshes(hops):
    inputs = {
        "token": ("Text", [hops["viewer"]]),
        "site": ("Text", ["gh"]),
        "points": ("Point", [(x, y, 0.0) for x, y in LINE]),
        "crest_width": ("Number", [0.9]),
    }
    out = read_outputs(_solve(hops["plain"], "/hops/embankment", inputs))
    preview = (
        hops["admin"]
        .post(
            f"/v1/sites/gh/designs/{hops['design']['id']}/preview",
            json={"spec": SPEC, "overrides": {"crest.width_m": 0.9}},
            params={"format": "summary"},
        )
        .json()
    )
    assert out["free_value"] == [preview["free_value"]]
    assert out["cut"] == [preview["volumes"]["cut_m3"]]
    assert out["fill"] == [preview["volumes"]["fill_m3"]]
    mesh = _mesh(out["mesh"][0])
    assert len(mesh.Vertices) == 150 * 180 and mesh.Faces.Count == 2 * 149 * 179
    assert out["part_names"] == ["swale", "front_face", "crest", "back_face"]
    part_faces = sum(_mesh(p).Faces.Count for p in out["parts"])
    assert 0 < part_faces < mesh.Faces.Count  # the outside holds the rest


def test_a_new_line_and_thinning_through_the_component_url(hops):
    line = [(x, y + 1.0, 0.0) for x, y in LINE]
    body = solve_request(
        "/hops/embankment",
        {
            "token": ("Text", [hops["viewer"]]),
            "site": ("Text", ["gh"]),
            "points": ("Point", line),
            "step": ("Integer", [2]),
        },
    )
    r = hops["plain"].post("/hops/embankment", json=body | GH_FIELDS)
    out = read_outputs(r.json())
    mesh = _mesh(out["mesh"][0])
    assert len(mesh.Vertices) == 75 * 90


def test_upload_survey_then_latest_revision(hops):
    admin_token = hops["server"].admin_token
    ground = map_from_bytes(SITE_TIF, "tif")
    x, y = ground.frame.cell_centers()
    points = np.c_[x.ravel(), y.ravel(), ground.z_m.ravel() - 0.005]
    out = read_outputs(
        _solve(
            hops["plain"],
            "/hops/upload_survey",
            {
                "token": ("Text", [admin_token]),
                "site": ("Text", ["gh"]),
                "points": ("Point", points.tolist()),
                "source": ("Text", ["drone"]),
            },
        )
    )
    assert out["valid_share"] == [1.0] and len(out["jobs"]) == 1
    survey = hops["admin"].get(f"/v1/sites/gh/surveys/{out['survey'][0]}").json()
    assert survey["source"] == "drone"
    design_id = hops["design"]["id"]
    hops["admin"].get(
        f"/v1/sites/gh/designs/{design_id}/revisions", params={"after": 1, "timeout": 30}
    )
    out = read_outputs(
        _solve(
            hops["plain"],
            "/hops/latest_revision",
            {
                "token": ("Text", [hops["viewer"]]),
                "site": ("Text", ["gh"]),
                "design": ("Integer", [design_id]),
            },
        )
    )
    latest = hops["admin"].get(f"/v1/sites/gh/designs/{design_id}/revisions/latest").json()
    assert out["number"] == [latest["number"]] == [2]
    assert out["free_value"] == [latest["free_value"]]
    curve = rhino3dm.CommonObject.Decode(out["line"][0])
    assert LINE[0] == [curve.PointAtStart.X, curve.PointAtStart.Y]
    assert len(_mesh(out["mesh"][0]).Vertices) == 150 * 180


def test_hops_auth_is_the_apis(hops):
    inputs = {"site": ("Text", ["gh"]), "design": ("Integer", [hops["design"]["id"]])}
    r = hops["plain"].post("/solve", json=solve_request("/hops/latest_revision", inputs))
    assert r.status_code == 401
    upload = {
        "token": ("Text", [hops["viewer"]]),
        "site": ("Text", ["gh"]),
        "points": ("Point", [(1.0, 1.0, 450.0)]),
    }
    r = hops["plain"].post("/solve", json=solve_request("/hops/upload_survey", upload))
    assert r.status_code == 403
    assert r.headers["content-type"] == "application/problem+json"


def test_bad_inputs_come_back_as_hops_errors(hops):
    token = {"token": ("Text", [hops["viewer"]])}
    r = hops["plain"].post(
        "/solve", json=solve_request("/hops/embankment", token | {"site": ("Text", ["gh"])})
    )
    assert r.status_code == 200
    assert r.json()["errors"] == ["input 'points' of Embankment needs a value"]
    r = hops["plain"].post("/solve", json=solve_request("/hops/nothing", token))
    assert r.status_code == 404
