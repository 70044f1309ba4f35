"""Hops components served by the service: the requests Grasshopper sends (the metadata GET
and a solve POST with its data tree), the geometry decoded with rhino3dm."""

from __future__ import annotations

import json
from importlib.resources import files

import numpy as np
import pytest
import rhino3dm
from svc_helpers import start_server

from embank.design.spec_fields import PARAMETERS
from embank.schemas.hops import MANY, read_outputs, solve_request
from embank.service.http.hops_components import SECTION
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
        "token", "site", "points", "curve", "design", "survey", "swale_depth", "swale_width",
        "side_slope", "front_slope", "crest_height", "crest_width", "back_slope", "step",
    ]  # fmt: skip
    points = meta["Inputs"][2]
    assert (points["ParamType"], points["ResultType"], points["AtMost"]) == (
        "Point",
        "Rhino.Geometry.Point3d",
        2147483647,
    )
    assert [p["Name"] for p in meta["Outputs"]] == [
        "mesh", "cut", "fill", "free_value", "balanced", "imbalance", "checks", "parts",
        "part_names",
    ]  # fmt: skip
    names = [c["Name"] for c in hops["plain"].get("/hops").json()]
    assert names == [
        "Site", "Survey", "Upload survey", "Embankment", "Preview", "Save as spec revision",
        "Latest revision", "Checks",
    ]  # fmt: skip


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
    assert r.json()["errors"] == [
        "give the design line as input 'points' or as input 'curve' of Embankment, not neither"
    ]
    r = hops["plain"].post("/solve", json=solve_request("/hops/nothing", token))
    assert r.status_code == 404


def _as_hops_sends(client, uri: str, given: dict) -> dict:
    """The body Hops posts to /solve (RemoteDefinition.Solve): every input, the ones left
    unwired holding their Default, and the pointer as the path without its leading slash."""
    meta = client.get(uri).json()
    defaults = {
        p["Name"]: (p["ParamType"], [p["Default"]]) for p in meta["Inputs"] if "Default" in p
    }
    return solve_request(uri.lstrip("/"), defaults | given) | GH_FIELDS


def _hops_schema(r) -> tuple[list[str], list[str]]:
    """(errors, warnings) of a reply read as Hops reads every reply: Newtonsoft's
    JsonConvert.DeserializeObject<Resthopper.IO.Schema> (names matched without case; values
    a list it loops on, errors and warnings lists of strings)."""
    document = r.json()
    assert isinstance(document, dict)
    fields = {key.lower(): value for key, value in document.items()}
    assert isinstance(fields.get("values"), list)
    errors, warnings = fields.get("errors", []), fields.get("warnings", [])
    assert all(isinstance(m, str) for m in [*errors, *warnings])
    return errors, warnings


def test_single_inputs_are_items_and_sections_are_sliders_of_the_spec_bounds(hops):
    inputs = {p["Name"]: p for p in hops["plain"].get("/hops/embankment").json()["Inputs"]}
    access = {name: (p["AtLeast"], p["AtMost"], "Default" in p) for name, p in inputs.items()}
    assert access.pop("points") == (0, MANY, False)  # the line: points or a curve
    assert access.pop("curve") == (0, 1, False)
    assert access.pop("site") == (1, 1, False)
    assert set(access.values()) == {(1, 1, True)}  # items (sliders) holding their Default
    for name, path in SECTION.items():
        spec = PARAMETERS[path]
        given = (inputs[name]["Default"], inputs[name]["Minimum"], inputs[name]["Maximum"])
        assert given == (spec.default, spec.range.low, spec.range.high), name
    assert (inputs["crest_width"]["Default"], inputs["crest_width"]["Maximum"]) == (0.5, 50.0)


def test_several_values_for_one_input_name_it(hops):
    body = _as_hops_sends(
        hops["plain"],
        "/hops/embankment",
        {
            "token": ("Text", [hops["viewer"]]),
            "site": ("Text", ["gh"]),
            "points": ("Point", [(x, y, 0.0) for x, y in LINE]),
            "crest_width": ("Number", [0.5, 0.9, 1.2]),
        },
    )
    r = hops["plain"].post("/solve", json=body)
    assert r.status_code == 200
    assert _hops_schema(r) == (["input 'crest_width' of Embankment takes one value, not 3"], [])


def test_the_rhino_compute_key_header_is_the_token(hops):
    latest = {"site": ("Text", ["gh"]), "design": ("Integer", [hops["design"]["id"]])}
    body = _as_hops_sends(hops["plain"], "/hops/latest_revision", latest)
    r = hops["plain"].post("/solve", json=body, headers={"RhinoComputeKey": hops["viewer"]})
    assert r.status_code == 200 and _hops_schema(r) == ([], [])
    assert read_outputs(r.json())["number"][0] >= 1


def _failures(hops) -> list[tuple[str, object, int, str, str]]:
    """(case, its reply, status, the problem's title, its detail) of every way a Hops
    solve fails before or in its solver."""
    plain, viewer = hops["plain"], hops["viewer"]
    latest = {"site": ("Text", ["gh"]), "design": ("Integer", [hops["design"]["id"]])}
    upload = {
        "token": ("Text", [viewer]),
        "site": ("Text", ["gh"]),
        "points": ("Point", [(1, 1, 450)]),
    }
    unauthorized = "Missing or unknown token"
    return [
        ("no token", plain.post("/solve", json=_as_hops_sends(plain, "/hops/latest_revision", latest)),
         401, unauthorized, "no valid token: a Hops solve carries it in its 'token' input within the "
         "first 65,536 bytes of the body (hops_token_window_bytes; Hops sends it first), or in an "
         "'Authorization: Bearer <token>' header"),
        ("bad token", plain.post("/solve", json=_as_hops_sends(plain, "/hops/latest_revision", latest),
                                 headers={"RhinoComputeKey": "emb_" + "x" * 40}),
         401, unauthorized, "the token is unknown or revoked"),
        ("viewer's upload", plain.post("/solve", json=_as_hops_sends(plain, "/hops/upload_survey", upload)),
         403, "Outside the token's role or sites", "role 'viewer' may not upload survey"),
        ("too big", plain.post("/solve", content=b" " * (4 * 1024 * 1024 + 1),
                               headers={"RhinoComputeKey": viewer, "Content-Type": "application/json"}),
         413, "Upload over the size limit", "the request body of 4,194,305 bytes exceeds the limit "
         "of 4,194,304 bytes for a Hops solve (hops_max_bytes)"),
        ("step out of range", plain.post("/solve", json=_as_hops_sends(
            plain, "/hops/latest_revision", latest | {"step": ("Integer", [2**40])}),
            headers={"RhinoComputeKey": viewer}),
         422, "Bad Hops request", f"input 'step' is {2**40:,}, outside 0 .. 2,147,483,647"),
    ]  # fmt: skip


def test_every_failure_reaches_the_canvas_as_hops_errors(hops):
    for case, r, status, title, detail in _failures(hops):
        assert r.status_code == status, (case, r.text)
        assert r.headers["content-type"] == "application/problem+json", case
        problem = r.json()
        assert (problem["status"], problem["title"], problem["detail"]) == (status, title, detail)
        assert _hops_schema(r) == ([f"{title}: {detail}"], []), case


def test_an_unbalanced_design_is_a_hops_warning(hops):
    section = {name: PARAMETERS[path].default for name, path in SECTION.items()}
    section |= {"swale_depth": 3.0, "swale_width": 20.0}  # far more cut than the fill takes
    given = {name: ("Number", [value]) for name, value in section.items()}
    line = {"points": ("Point", [(x, y, 0.0) for x, y in LINE]), "site": ("Text", ["gh"])}
    line |= {"design": ("Integer", [hops["design"]["id"]])}  # the preview's original ground
    body = _as_hops_sends(hops["plain"], "/hops/embankment", line | given)
    r = hops["plain"].post("/solve", json=body, headers={"RhinoComputeKey": hops["viewer"]})
    preview = (
        hops["admin"]
        .post(
            f"/v1/sites/gh/designs/{hops['design']['id']}/preview",
            json={"spec": SPEC, "overrides": {SECTION[k]: v for k, v in section.items()}},
            params={"format": "summary"},
        )
        .json()
    )
    assert preview["balanced"] is False and preview["imbalance_m3"] < 0
    volumes = preview["volumes"]
    assert r.status_code == 200
    assert _hops_schema(r) == (
        [],
        [
            f"the design does not balance: {-preview['imbalance_m3']:,.1f} m3 of soil left over "
            f"at crest.height_m = {preview['free_value']:g} (cut {volumes['cut_m3']:,.1f} m3, "
            f"fill {volumes['fill_m3']:,.1f} m3)"
        ],
    )
    assert read_outputs(r.json())["free_value"] == [preview["free_value"]]


def test_a_curve_input_is_the_design_line(hops):
    polyline = rhino3dm.Polyline(len(LINE))
    for x, y in LINE:
        polyline.Add(x, y, 0.0)
    base = {"token": ("Text", [hops["viewer"]]), "site": ("Text", ["gh"])}
    by_points = base | {"points": ("Point", [(x, y, 0.0) for x, y in LINE])}
    by_curve = base | {"curve": ("Curve", [polyline.ToPolylineCurve().Encode()])}
    solved = [
        read_outputs(_solve(hops["plain"], "/hops/embankment", inputs))
        for inputs in (by_points, by_curve)
    ]
    assert solved[1]["free_value"] == solved[0]["free_value"]
    assert solved[1]["cut"] == solved[0]["cut"] and solved[1]["fill"] == solved[0]["fill"]
    r = hops["plain"].post("/solve", json=solve_request("/hops/embankment", by_points | by_curve))
    assert _hops_schema(r) == (
        ["give the design line as input 'points' or as input 'curve' of Embankment, not both"],
        [],
    )
