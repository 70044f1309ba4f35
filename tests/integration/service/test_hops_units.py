"""Hops' modelunits: geometry comes in and goes out in the document's units (a millimetre
document's reply is the metre document's times 1000), and the components a designer needs
(Site, Preview, Save as spec revision, Checks) answer as their REST twins do."""

from __future__ import annotations

import io
import json
from importlib.resources import files

import numpy as np
import pytest
import rhino3dm
from svc_helpers import start_server

from embank.schemas.hops import read_outputs, solve_request
from tests.support.polling import wait_until

pytestmark = pytest.mark.xdist_group("hops-units")
SITE_TIF = files("embank.examples").joinpath("site.tif").read_bytes()
SPEC = json.loads(files("embank.examples").joinpath("s-curve.json").read_text())
FRAME = {"origin_x_m": 0.0, "origin_y_m": 0.0, "resolution_m": 0.2, "rows": 150, "cols": 180}
LINE = SPEC["design_line"]["points"]
MM = 1000.0  # millimetres a metre


@pytest.fixture(scope="module")
def hops(tmp_path_factory):
    server = start_server(
        f"sqlite:///{tmp_path_factory.mktemp('hops-units') / 'h.db'}",
        design_engine="embank.service.pipeline.engine:DesignPackageEngine",
    )
    admin = server.client(server.admin_token)
    assert admin.post("/v1/sites", json={"name": "u", "frame": FRAME}).status_code == 201
    up = admin.post("/v1/sites/u/surveys", content=SITE_TIF, headers={"Content-Type": "image/tiff"})
    assert up.status_code == 201, up.text
    design = admin.post("/v1/sites/u/designs", json=SPEC).json()
    _revised(admin, design["id"], 1)
    yield {"server": server, "admin": admin, "design": design}
    admin.close()
    server.stop()


def _revised(admin, design: int, number: int) -> dict:
    """The design's latest revision once it is number and its checks are made (the workers
    make both)."""
    url = f"/v1/sites/u/designs/{design}/revisions/latest"

    def made() -> bool:
        r = admin.get(url)
        latest = r.json() if r.status_code == 200 else {}
        return (
            latest.get("number") == number and (latest.get("checks") or {}).get("state") == "done"
        )

    assert wait_until(made, deadline_s=60)
    return admin.get(url).json()


def _solve(client, pointer: str, inputs: dict, units: str = "Meters") -> dict:
    body = solve_request(pointer, inputs) | {"modelunits": units, "absolutetolerance": 0.001}
    r = client.post("/solve", json=body)
    assert r.status_code == 200, r.text
    answer = r.json()
    assert not answer.get("errors"), answer["errors"]
    return read_outputs(answer)


def _vertices(data) -> np.ndarray:
    mesh = rhino3dm.CommonObject.Decode(data)
    assert isinstance(mesh, rhino3dm.Mesh)
    return np.array([(p.X, p.Y, p.Z) for p in mesh.Vertices.ToPoint3dArray()])


def _curve_points(data) -> np.ndarray:
    polyline = rhino3dm.CommonObject.Decode(data).TryGetPolyline()
    return np.array([(polyline[i].X, polyline[i].Y, polyline[i].Z) for i in range(polyline.Count)])


def _embankment_inputs(scale: float) -> dict:
    return {
        "site": ("Text", ["u"]),
        "points": ("Point", [(x * scale, y * scale, 0.0) for x, y in LINE]),
        "crest_width": ("Number", [0.9]),  # numbers stay in their named unit [m]
        "step": ("Integer", [4]),
    }


def test_a_millimetre_embankment_is_the_metre_one_times_1000(hops):
    admin = hops["admin"]
    metres = _solve(admin, "hops/embankment", _embankment_inputs(1.0))
    millimetres = _solve(admin, "hops/embankment", _embankment_inputs(MM), "Millimeters")
    for name in ("cut", "fill", "free_value", "imbalance"):  # the same design, [m3] stay [m3]
        assert millimetres[name] == pytest.approx(metres[name], rel=1e-9, abs=1e-9), name
    for name in ("balanced", "checks", "part_names"):
        assert millimetres[name] == metres[name], name
    for m, mm in zip(
        [*metres["mesh"], *metres["parts"]],
        [*millimetres["mesh"], *millimetres["parts"]],
        strict=True,
    ):
        np.testing.assert_allclose(_vertices(mm), _vertices(m) * MM, rtol=1e-6)


def test_a_curve_in_feet_is_the_metre_curve(hops):
    def curve(scale: float) -> dict:
        polyline = rhino3dm.Polyline(len(LINE))
        for x, y in LINE:
            polyline.Add(x * scale, y * scale, 0.0)
        return {
            "site": ("Text", ["u"]),
            "curve": ("Curve", [polyline.ToPolylineCurve().Encode()]),
            "step": ("Integer", [6]),
        }

    feet = 1.0 / 0.3048
    metres = _solve(hops["admin"], "hops/embankment", curve(1.0))
    in_feet = _solve(hops["admin"], "hops/embankment", curve(feet), "Feet")
    assert in_feet["cut"] == pytest.approx(metres["cut"], rel=1e-9)
    np.testing.assert_allclose(
        _vertices(in_feet["mesh"][0]), _vertices(metres["mesh"][0]) * feet, rtol=1e-6
    )


def test_latest_revision_in_millimetres_is_the_metre_one_times_1000(hops):
    inputs = {
        "site": ("Text", ["u"]),
        "design": ("Integer", [hops["design"]["id"]]),
        "step": ("Integer", [5]),
    }
    metres = _solve(hops["admin"], "hops/latest_revision", inputs)
    millimetres = _solve(hops["admin"], "hops/latest_revision", inputs, "Millimeters")
    assert millimetres["number"] == metres["number"] and millimetres["cut"] == metres["cut"]
    np.testing.assert_allclose(
        _vertices(millimetres["mesh"][0]), _vertices(metres["mesh"][0]) * MM, rtol=1e-6
    )
    line_m, line_mm = _curve_points(metres["line"][0]), _curve_points(millimetres["line"][0])
    np.testing.assert_allclose(line_mm, line_m * MM, rtol=1e-9)
    np.testing.assert_allclose(line_m[:, :2], np.round(LINE, 4), atol=1e-9)


def test_points_of_a_survey_in_centimetres_are_gridded_in_metres(hops):
    admin = hops["admin"]
    assert admin.post("/v1/sites", json={"name": "cm", "frame": FRAME}).status_code == 201
    xy = np.stack(np.meshgrid(np.arange(180) * 0.2 + 0.1, np.arange(150) * 0.2 + 0.1), -1).reshape(
        -1, 2
    )
    z = 0.02 * xy[:, 0] + 1.0
    points = [
        (x * 100, y * 100, h * 100) for (x, y), h in zip(xy.tolist(), z.tolist(), strict=True)
    ]
    inputs = {"site": ("Text", ["cm"]), "points": ("Point", points)}
    out = _solve(admin, "hops/upload_survey", inputs, "Centimeters")
    stored = admin.get(f"/v1/sites/cm/surveys/{out['survey'][0]}/map", params={"format": "npy"})
    heights = np.load(io.BytesIO(stored.content))
    np.testing.assert_allclose(heights, z.reshape(150, 180), atol=1e-5)


def test_an_unknown_unit_is_a_hops_error_naming_it(hops):
    body = solve_request("hops/embankment", _embankment_inputs(1.0)) | {"modelunits": "Parsecs"}
    answer = hops["admin"].post("/solve", json=body).json()
    assert answer["values"] == [] and "Parsecs" in answer["errors"][0]
    assert "Millimeters, Centimeters, Meters, Feet or Inches" in answer["errors"][0]


def test_site_gives_its_grid_boundary_and_ground_in_the_documents_units(hops):
    out = _solve(
        hops["admin"],
        "hops/site",
        {"site": ("Text", ["u"]), "step": ("Integer", [3])},
        "Millimeters",
    )
    assert out["origin"] == [{"X": 0.0, "Y": 0.0, "Z": 0.0}]
    assert (out["resolution"], out["rows"], out["cols"]) == ([0.2], [150], [180])
    corners = _curve_points(out["boundary"][0])
    np.testing.assert_allclose(
        corners[:, :2], [[0, 0], [36000, 0], [36000, 30000], [0, 30000], [0, 0]]
    )
    ground = _vertices(out["ground"][0])
    assert len(ground) == 50 * 60 and ground[:, 0].max() == pytest.approx((177 * 0.2 + 0.1) * MM)
    assert out["designs"] == [hops["design"]["id"]] and out["design_names"] == [
        hops["design"]["name"]
    ]


def test_preview_is_the_rest_preview_and_stores_nothing(hops):
    design = hops["design"]["id"]
    admin = hops["admin"]
    before = admin.get(f"/v1/sites/u/designs/{design}").json()
    inputs = {
        "site": ("Text", ["u"]),
        "design": ("Integer", [design]),
        "crest_width": ("Number", [0.8]),
        "step": ("Integer", [6]),
    }
    out = _solve(admin, "hops/preview", inputs)
    rest = admin.post(
        f"/v1/sites/u/designs/{design}/preview",
        json={"overrides": {"crest.width_m": 0.8}},
        params={"format": "summary"},
    ).json()
    assert out["cut"] == [rest["volumes"]["cut_m3"]] and out["free_value"] == [rest["free_value"]]
    latest = admin.get(f"/v1/sites/u/designs/{design}/revisions/latest").json()
    assert out["cut_change"] == [
        pytest.approx(rest["volumes"]["cut_m3"] - latest["volumes"]["cut_m3"])
    ]
    assert admin.get(f"/v1/sites/u/designs/{design}").json() == before


def test_save_as_spec_revision_is_a_patch_with_overrides_and_checks_follow(hops):
    admin = hops["admin"]
    made = admin.post("/v1/sites/u/designs", json=SPEC | {"name": "saved"}).json()
    _revised(admin, made["id"], 1)
    inputs = {
        "site": ("Text", ["u"]),
        "design": ("Integer", [made["id"]]),
        "crest_width": ("Number", [0.7]),
    }
    out = _solve(admin, "hops/save_spec", inputs)
    assert out["design"] == [made["id"]] and out["state"] == ["active"]
    assert admin.get(f"/v1/sites/u/designs/{made['id']}").json()["spec"]["crest"]["width_m"] == 0.7
    latest = _revised(admin, made["id"], 2)
    assert latest["cause"] == "spec"
    nothing = solve_request(
        "hops/save_spec", {"site": ("Text", ["u"]), "design": ("Integer", [made["id"]])}
    )
    assert "nothing to save" in admin.post("/solve", json=nothing).json()["errors"][0]
    checks = {"site": ("Text", ["u"]), "design": ("Integer", [made["id"]])}
    out = _solve(admin, "hops/checks", checks)
    rest = admin.get(f"/v1/sites/u/designs/{made['id']}/revisions/{out['number'][0]}/checks").json()
    assert out["number"] == [latest["number"]]
    assert out["drains"] == [rest["counts"]["drains"]] and out["ponds"] == [rest["counts"]["ponds"]]
    assert out["messages"] == rest["messages"]


def test_a_site_without_a_survey_gives_its_grid_and_warns_of_no_ground(hops):
    admin = hops["admin"]
    assert admin.post("/v1/sites", json={"name": "bare", "frame": FRAME}).status_code == 201
    body = solve_request("hops/site", {"site": ("Text", ["bare"])})
    answer = admin.post("/solve", json=body).json()
    assert answer["warnings"] == ["site 'bare' has no survey yet: no ground mesh"]
    out = read_outputs(answer)
    assert (out["rows"], out["cols"], out["ground"]) == ([150], [180], [])
