"""The designer's side of the API with the real design package: the example survey and spec as
they are, multipart upload, downloads with file names, Rhino files, the height picture."""

from __future__ import annotations

import io
import json
from importlib.resources import files

import numpy as np
import pytest
from svc_helpers import start_server

from embank.terrain.parts import Part

# one pytest-xdist worker runs the module (--dist loadgroup): its module fixtures are made once
pytestmark = pytest.mark.xdist_group("designer_api")
REAL = "embank.service.pipeline.engine:DesignPackageEngine"
SITE_TIF = files("embank.examples").joinpath("site.tif").read_bytes()
SPEC = json.loads(files("embank.examples").joinpath("s-curve.json").read_text())
FRAME = {"origin_x_m": 0.0, "origin_y_m": 0.0, "resolution_m": 0.2, "rows": 150, "cols": 180}
BROWSER_ACCEPT = (
    "text/html,application/xhtml+xml,application/xml;q=0.9,image/avif,image/webp,*/*;q=0.8"
)


@pytest.fixture(scope="module")
def real(tmp_path_factory):
    server = start_server(
        f"sqlite:///{tmp_path_factory.mktemp('designer') / 'd.db'}",
        decode_workers=True,
        design_engine=REAL,
    )
    yield server
    server.stop()


@pytest.fixture(scope="module")
def design(real):
    """The example site.tif uploaded as a multipart form, the bare s-curve.json posted."""
    with real.client(real.admin_token) as c:
        assert c.post("/v1/sites", json={"name": "example", "frame": FRAME}).status_code == 201
        r = c.post(
            "/v1/sites/example/surveys",
            files={"file": ("site.tif", SITE_TIF, "application/octet-stream")},
            params={"source": "drone"},
        )
        assert r.status_code == 201, r.text
        assert r.json()["input_format"] == "tif" and r.json()["valid_share"] == 1.0
        r = c.post("/v1/sites/example/designs", json=SPEC)
        assert r.status_code == 201, r.text
        body = r.json()
        assert body["name"] == "s-curve" and body["spec"] == SPEC
        return body


@pytest.fixture()
def client(real):
    with real.client(real.admin_token) as c:
        yield c


def test_a_bare_spec_without_a_name_needs_the_query_name(client, design):
    spec = {k: v for k, v in SPEC.items() if k != "name"}
    r = client.post("/v1/sites/example/designs", json=spec)
    assert r.status_code == 422
    assert r.headers["content-type"] == "application/problem+json"
    assert r.json()["detail"] == "body.name: a bare spec needs a string 'name' or the query ?name="
    r = client.post("/v1/sites/example/designs", json=spec, params={"name": "second"})
    assert r.status_code == 201 and r.json()["name"] == "second"


def test_a_multipart_upload_without_a_file_part_is_refused(client, design):
    r = client.post("/v1/sites/example/surveys", files={"note": (None, b"no file")})
    assert r.status_code == 422
    assert r.json()["detail"] == (
        "the multipart upload holds no file part (a field with a filename)"
    )
    r = client.post(
        "/v1/sites/example/surveys", files={"file": ("notes.txt", b"hello", "text/plain")}
    )
    assert r.status_code == 415
    assert "names no upload format" in r.json()["detail"]


@pytest.mark.parametrize(
    ("fmt", "media", "name"),
    [
        ("json", "application/json", "example-d{d}-r1-desired.json"),
        ("tif", "image/tiff", "example-d{d}-r1-desired.tif"),
        ("landxml", "application/vnd.landxml+xml", "example-d{d}-r1-desired.xml"),
        ("3dm", "model/vnd.3dm", "example-d{d}-r1-desired.3dm"),
        ("ply", "application/x-ply", "example-d{d}-r1-desired.ply"),
        ("compas", "application/vnd.compas+json", "example-d{d}-r1-desired.compas.json"),
        ("png", "image/png", "example-d{d}-r1-desired.png"),
    ],
)
def test_downloads_carry_a_file_name_with_its_extension(client, design, fmt, media, name):
    r = client.get(
        f"/v1/sites/example/designs/{design['id']}/revisions/1/desired", params={"format": fmt}
    )
    assert r.status_code == 200, r.text
    assert r.headers["content-type"].split(";")[0] == media
    expected = name.format(d=design["id"])
    assert r.headers["content-disposition"] == f'attachment; filename="{expected}"'


def test_a_browser_gets_the_map_json_not_landxml(client, design):
    r = client.get(
        f"/v1/sites/example/designs/{design['id']}/revisions/1/desired",
        headers={"Accept": BROWSER_ACCEPT},
    )
    assert r.headers["content-type"] == "application/json"
    assert r.json()["frame"]["cols"] == 180


def test_png_of_desired_is_the_height_picture_not_the_cut_fill(client, design):
    from matplotlib.image import imread

    base = f"/v1/sites/example/designs/{design['id']}/revisions/1"
    heights = client.get(f"{base}/desired", params={"format": "png"}).content
    cutfill = client.get(f"{base}/pictures/cutfill").content
    assert heights[:8] == b"\x89PNG\r\n\x1a\n" and heights != cutfill
    assert imread(io.BytesIO(heights)).shape[2] in (3, 4)


def test_the_3dm_download_opens_in_rhino3dm_with_part_layers(client, design, tmp_path):
    import rhino3dm

    r = client.get(
        f"/v1/sites/example/designs/{design['id']}/revisions/1/desired", params={"format": "3dm"}
    )
    path = tmp_path / "desired.3dm"
    path.write_bytes(r.content)
    model = rhino3dm.File3dm.Read(str(path))
    names = sorted(layer.Name for layer in model.Layers)
    assert names == ["back_face", "crest", "design_line", "front_face", "outside", "swale"]
    faces = sum(
        o.Geometry.Faces.Count for o in model.Objects if isinstance(o.Geometry, rhino3dm.Mesh)
    )
    assert faces == 2 * (150 - 1) * (180 - 1)
    (curve,) = [o.Geometry for o in model.Objects if isinstance(o.Geometry, rhino3dm.Curve)]
    assert SPEC["design_line"]["points"][0] == [curve.PointAtStart.X, curve.PointAtStart.Y]
    desired = np.load(
        io.BytesIO(
            client.get(
                f"/v1/sites/example/designs/{design['id']}/revisions/1/desired",
                params={"format": "npy"},
            ).content
        )
    )
    mesh_z = np.concatenate(
        [
            [p.Z for p in o.Geometry.Vertices.ToPoint3dArray()]
            for o in model.Objects
            if isinstance(o.Geometry, rhino3dm.Mesh)
        ]
    )
    assert np.isin(mesh_z, desired.astype(np.float64)).all()


def test_preview_moves_a_parameter_and_stores_nothing(client, design):
    base = f"/v1/sites/example/designs/{design['id']}"
    before = client.get(f"{base}/revisions").json()
    r = client.post(f"{base}/preview", json={"overrides": {"crest.width_m": {"value": 1.2}}})
    assert r.status_code == 200, r.text
    wide = r.json()
    assert wide["balanced"] is True and wide["free_parameter"] == "crest.height_m"
    same = client.post(f"{base}/preview", json={}).json()
    revision = client.get(f"{base}/revisions/1").json()
    assert same["free_value"] == revision["free_value"]  # no override: revision 1 again
    assert same["volumes"]["fill_m3"] == revision["volumes"]["fill_m3"]
    assert wide["free_value"] < same["free_value"]  # a wider crest balances lower
    assert wide["desired"]["frame"]["cols"] == 180
    assert client.get(f"{base}/revisions").json() == before
    summary = client.post(f"{base}/preview", json={}, params={"format": "summary"}).json()
    assert "desired" not in summary and summary["free_value"] == same["free_value"]
    npy = client.post(f"{base}/preview", json={}, params={"format": "npy"})
    assert json.loads(npy.headers["x-embank-preview"])["free_value"] == same["free_value"]
    assert np.load(io.BytesIO(npy.content)).shape == (150, 180)
    whole = client.post(f"{base}/preview", json={"spec": SPEC}).json()
    assert whole["free_value"] == same["free_value"]


def test_a_preview_with_a_step_sends_every_step_th_cell_of_the_same_design(client, design):
    base = f"/v1/sites/example/designs/{design['id']}"
    wide = {"overrides": {"crest.width_m": {"value": 1.2}}}
    whole = client.post(f"{base}/preview", json=wide, params={"format": "npy"})
    coarse = client.post(f"{base}/preview", json=wide, params={"format": "npy", "step": 4})
    assert coarse.status_code == 200, coarse.text
    full_z, coarse_z = np.load(io.BytesIO(whole.content)), np.load(io.BytesIO(coarse.content))
    assert coarse_z.shape == (38, 45)  # rows 1, 5, ..., 149 and cols 1, 5, ..., 177
    assert np.array_equal(coarse_z.view(np.uint32), full_z[1::4, 1::4].view(np.uint32))
    head, head_full = (json.loads(r.headers["x-embank-preview"]) for r in (coarse, whole))
    assert head["step"] == 4 and head_full["step"] == 1
    coarse_frame = {**FRAME, "resolution_m": 0.8, "rows": 38, "cols": 45, "crs": None}
    # cell (0, 0) is centred on cell (1, 1) of the site, x = y = 0.3 m: the origin moves
    coarse_frame |= {"origin_x_m": pytest.approx(-0.1), "origin_y_m": pytest.approx(-0.1)}
    assert head["desired_frame"] == coarse_frame
    assert head_full["desired_frame"] == {**FRAME, "crs": None}
    assert head["volumes"] == head_full["volumes"]  # computed on every cell all the same
    as_json = client.post(f"{base}/preview", json=wide, params={"step": 4}).json()
    assert as_json["desired"]["frame"] == coarse_frame
    three = client.post(f"{base}/preview", json=wide, params={"step": 3, "format": "summary"})
    assert three.json()["desired_frame"]["origin_x_m"] == 0.0  # odd steps keep the origin


def _labels(doc: dict) -> np.ndarray:
    """The part labels of a map JSON document (float32 values, row-major)."""
    import base64

    frame = doc["frame"]
    z = np.frombuffer(base64.b64decode(doc["z_b64"]), dtype="<f4")
    return z.reshape(frame["rows"], frame["cols"])


def test_a_json_preview_carries_the_part_layer_of_the_previewed_design(client, design):
    base = f"/v1/sites/example/designs/{design['id']}"
    same = client.post(f"{base}/preview", json={}).json()
    saved = client.get(f"{base}/revisions/1/parts", params={"format": "json"}).json()
    assert same["parts"]["frame"] == same["desired"]["frame"] == saved["frame"]
    assert np.array_equal(_labels(same["parts"]), _labels(saved))  # no override: revision 1's
    wide = {"overrides": {"crest.width_m": {"value": 1.2}}}
    moved = _labels(client.post(f"{base}/preview", json=wide).json()["parts"])
    crest = int(Part.CREST)
    assert (moved == crest).sum() > (_labels(saved) == crest).sum()  # a wider crest
    coarse = client.post(f"{base}/preview", json=wide, params={"step": 4}).json()
    assert np.array_equal(_labels(coarse["parts"]), moved[1::4, 1::4])
    summary = client.post(f"{base}/preview", json=wide, params={"format": "summary"}).json()
    assert "parts" not in summary


@pytest.mark.parametrize(
    ("step", "detail"),
    (
        (0, "greater than or equal to 1"),
        (400, "step 400 leaves no cell of the 150 x 180-cell map"),
    ),
)
def test_a_preview_step_that_fits_no_map_is_refused_naming_it(client, design, step, detail):
    base = f"/v1/sites/example/designs/{design['id']}"
    r = client.post(f"{base}/preview", json={}, params={"step": step, "format": "npy"})
    assert r.status_code == 422
    assert r.headers["content-type"].startswith("application/problem+json")
    assert detail in json.dumps(r.json())


def test_preview_refuses_bad_overrides_naming_them(client, design):
    base = f"/v1/sites/example/designs/{design['id']}"
    r = client.post(f"{base}/preview", json={"overrides": {"crest..width": 1}})
    assert r.status_code == 422
    assert r.json()["detail"] == (
        "spec: overrides['crest..width'] must be a dotted spec path such as 'crest.width_m'"
    )
    r = client.post(f"{base}/preview", json={"overrides": {"crest.width_m": -1.0}})
    assert r.status_code == 422 and r.json()["detail"].startswith("spec: crest.width_m")


def _wait_revision(client, base: str, number: int) -> dict:
    got = client.get(f"{base}/revisions", params={"after": number - 1, "timeout": 30}).json()
    assert [r["number"] for r in got] == [number], got
    return got[0]


def test_patching_the_spec_makes_a_spec_revision_and_guards_locked_parts(client):
    from embank.schemas.maps import MapPayload
    from embank.terrain.io import map_from_bytes

    assert client.post("/v1/sites", json={"name": "patching", "frame": FRAME}).status_code == 201
    ground = map_from_bytes(SITE_TIF, "tif")
    client.post(
        "/v1/sites/patching/surveys", content=SITE_TIF, headers={"Content-Type": "image/tiff"}
    )
    design = client.post("/v1/sites/patching/designs", json=SPEC).json()
    base = f"/v1/sites/patching/designs/{design['id']}"
    r = client.patch(base, json={"overrides": {"crest.width_m.value": 1.0}})
    assert r.status_code == 200, r.text
    assert r.json()["spec"]["crest"]["width_m"]["value"] == 1.0
    second = _wait_revision(client, base, 2)
    first = client.get(f"{base}/revisions/1").json()
    assert second["cause"] == "spec" and second["survey_id"] == first["survey_id"]
    assert second["balanced"] and second["free_value"] < first["free_value"]
    assert client.get(f"{base}/revisions/1/spec").json() == SPEC
    assert client.get(f"{base}/revisions/2/spec").json()["crest"]["width_m"]["value"] == 1.0
    diff = client.get(f"{base}/revisions/2/spec/diff").json()
    assert diff == {
        "design_id": design["id"],
        "from_number": 1,
        "to_number": 2,
        "changes": [{"path": "crest.width_m.value", "before": 0.6, "after": 1.0}],
    }
    # before building: the swale may change freely; after a later survey it is locked
    lower = MapPayload.from_domain(ground.with_z(ground.z_m - 0.002)).model_dump_json()
    client.post(
        "/v1/sites/patching/surveys", content=lower, headers={"Content-Type": "application/json"}
    )
    assert _wait_revision(client, base, 3)["cause"] == "survey"
    r = client.patch(base, json={"overrides": {"swale.depth_m": 0.4}})
    assert r.status_code == 409
    assert r.json()["detail"] == (
        "building has started: swale.depth_m change a locked part (front_face, swale) or "
        "the line; send confirm_locked_change: true"
    )
    assert client.get(f"{base}/revisions").json()[-1]["number"] == 3  # nothing queued
    r = client.patch(
        base, json={"overrides": {"swale.depth_m": 0.4}, "confirm_locked_change": True}
    )
    assert r.status_code == 200, r.text
    assert _wait_revision(client, base, 4)["cause"] == "spec"
    changes = client.get(f"{base}/revisions/4/spec/diff", params={"against": 2}).json()["changes"]
    assert [c["path"] for c in changes] == ["swale.depth_m"]
    with client.stream(
        "GET",
        "/v1/sites/patching/events",
        params={"after": 0, "max_events": 16},  # 12 and each revision's checks event
    ) as stream:
        text = "".join(stream.iter_text())
    spec_events = [
        json.loads(block.split("data: ", 1)[1])
        for block in text.split("\n\n")
        if "event: spec" in block
    ]
    assert [(e["changed"], e["locked_changed"], e["confirmed"]) for e in spec_events] == [
        (["crest.width_m.value"], [], False),
        (["swale.depth_m"], ["swale.depth_m"], True),
    ]
    revision_causes = [
        json.loads(block.split("data: ", 1)[1])["cause"]
        for block in text.split("\n\n")
        if "event: revision" in block
    ]
    assert revision_causes == ["design", "spec", "survey", "spec"]


def test_every_download_names_its_file(client, design):
    base = f"/v1/sites/example/designs/{design['id']}"
    survey_id = client.get("/v1/sites/example/surveys").json()[0]["id"]
    expected = {
        f"{base}/revisions/1/parts?format=npy": f"example-d{design['id']}-r1-parts.npy",
        f"{base}/revisions/1/pictures/section": f"example-d{design['id']}-r1-section.png",
        f"{base}/progress/error-map?format=tif": f"example-d{design['id']}-error.tif",
        f"/v1/sites/example/surveys/{survey_id}/map?format=npy": f"example-survey{survey_id}.npy",
    }
    for path, name in expected.items():
        r = client.get(path)
        assert r.status_code == 200, (path, r.text[:200])
        assert r.headers["content-disposition"] == f'attachment; filename="{name}"', path
