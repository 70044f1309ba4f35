"""The issue's "done when": a LAZ survey, the example S-curve design, balanced revisions on new
surveys, every download format, and all of it intact after a restart (real design package)."""

from __future__ import annotations

import io
import json
from pathlib import Path

import httpx
import numpy as np
import pytest
from svc_helpers import start_server

from embank.design.synthetic import sloping_site
from embank.schemas.maps import MapPayload

EXAMPLE = Path(__file__).resolve().parents[3] / "examples" / "s-curve.json"
RES_M = 0.2


def laz_bytes(elevation, *, points_per_cell: int = 5, seed: int = 0) -> bytes:
    """Points scattered in every cell at the cell's height (so gridding gives it back)."""
    import laspy

    rng = np.random.default_rng(seed)
    x_c, y_c = elevation.frame.cell_centers()
    res = elevation.frame.resolution_m
    x = (
        np.repeat(x_c.ravel(), points_per_cell)
        + rng.uniform(-0.45, 0.45, x_c.size * points_per_cell) * res
    )
    y = (
        np.repeat(y_c.ravel(), points_per_cell)
        + rng.uniform(-0.45, 0.45, y_c.size * points_per_cell) * res
    )
    z = np.repeat(elevation.z_m.ravel().astype(np.float64), points_per_cell)
    header = laspy.LasHeader(point_format=3, version="1.2")
    header.scales = np.array([0.0001, 0.0001, 0.0001])
    header.offsets = np.array([0.0, 0.0, 0.0])
    las = laspy.LasData(header)
    las.x, las.y, las.z = x, y, z
    out = io.BytesIO()
    las.write(out, do_compress=True)
    return out.getvalue()


@pytest.fixture(scope="module")
def db_url(tmp_path_factory):
    return f"sqlite:///{tmp_path_factory.mktemp('real') / 'real.db'}"


def _client(server) -> httpx.Client:
    return server.client(server.admin_token)


def test_designer_loop_with_laz_and_the_s_curve_survives_a_restart(db_url):
    server = start_server(
        db_url,
        decode_workers=True,
        design_engine="embank.service.pipeline.engine:DesignPackageEngine",
    )
    ground = sloping_site(resolution_m=RES_M)
    f = ground.frame
    frame = {
        "origin_x_m": 0.0,
        "origin_y_m": 0.0,
        "resolution_m": RES_M,
        "rows": f.rows,
        "cols": f.cols,
    }
    try:
        with _client(server) as c:
            assert c.post("/v1/sites", json={"name": "s-curve", "frame": frame}).status_code == 201
            r = c.post(
                "/v1/sites/s-curve/surveys",
                content=laz_bytes(ground),
                params={"source": "drone", "format": "laz"},
            )
            assert r.status_code == 201, r.text
            survey = r.json()
            assert survey["input_format"] == "laz" and survey["valid_share"] == 1.0
            spec = json.loads(EXAMPLE.read_text())
            r = c.post("/v1/sites/s-curve/designs", json={"name": "S-curve", "spec": spec})
            assert r.status_code == 201, r.text
            design = r.json()
            assert design["swell_factor"] == 1.05 and design["locked_parts"] == [
                "swale",
                "front_face",
            ]
            rev1 = c.get(f"/v1/sites/s-curve/designs/{design['id']}/revisions/latest").json()
            assert rev1["number"] == 1 and rev1["balanced"]
            # Soil lost under the machine (Sect. 4.1): 1 cm less everywhere, 10.8 m3 over the
            # 30 m x 36 m site (design counts soil lost off the footprint since 91ea770: 5 cm,
            # 54 m3, is more than the 30 m3 design has); the design re-balances, lower.
            lower = MapPayload.from_domain(ground.with_z(ground.z_m - 0.01)).model_dump_json()
            r = c.post(
                "/v1/sites/s-curve/surveys",
                content=lower,
                headers={"Content-Type": "application/json"},
            )
            assert r.status_code == 201 and len(r.json()["jobs"]) == 1
            revs = c.get(
                f"/v1/sites/s-curve/designs/{design['id']}/revisions",
                params={"after": 1, "timeout": 30},
            ).json()
            assert [v["number"] for v in revs] == [2]
            assert revs[0]["balanced"] and revs[0]["free_value"] < rev1["free_value"], revs[0]
            base = f"/v1/sites/s-curve/designs/{design['id']}/revisions/2"
            downloads = {
                fmt: c.get(f"{base}/desired", params={"format": fmt})
                for fmt in ("json", "tif", "npy", "landxml", "obj", "stl", "glb", "png")
            }
            assert all(r.status_code == 200 for r in downloads.values()), {
                k: r.text[:200] for k, r in downloads.items()
            }
            assert downloads["tif"].content[:2] in (b"II", b"MM")
            assert downloads["png"].content[:8] == b"\x89PNG\r\n\x1a\n"
            assert downloads["glb"].content[:4] == b"glTF"
            assert b"<LandXML" in downloads["landxml"].content
            desired_npy = np.load(io.BytesIO(downloads["npy"].content))
            assert desired_npy.shape == (f.rows, f.cols)
            accept = c.get(f"{base}/desired", headers={"Accept": "model/stl"})
            assert accept.headers["content-type"] == "model/stl"
            for kind in ("cutfill", "error", "section"):
                pic = c.get(f"{base}/pictures/{kind}")
                assert pic.status_code == 200 and pic.content[:4] == b"\x89PNG", (
                    kind,
                    pic.text[:200],
                )
            progress = c.get(f"/v1/sites/s-curve/designs/{design['id']}/progress").json()
            assert progress["revision"] == 2 and 0.0 <= progress["moved_share"] <= 1.0
            error_map = c.get(f"/v1/sites/s-curve/designs/{design['id']}/progress/error-map").json()
            assert error_map["frame"]["rows"] == f.rows
    finally:
        server.stop()
    restarted = start_server(
        db_url, design_engine="embank.service.pipeline.engine:DesignPackageEngine"
    )
    try:
        with _client(restarted) as c:
            again = c.get(f"/v1/sites/s-curve/designs/{design['id']}/revisions").json()
            assert [v["number"] for v in again] == [1, 2]
            assert again[1]["free_value"] == revs[0]["free_value"]
            z = np.load(
                io.BytesIO(
                    c.get(
                        f"/v1/sites/s-curve/designs/{design['id']}/revisions/2/desired?format=npy"
                    ).content
                )
            )
            np.testing.assert_array_equal(z, desired_npy)
    finally:
        restarted.stop()


def test_mesh_plans_come_inline_and_server_paths_are_refused(tmp_path):
    server = start_server(
        f"sqlite:///{tmp_path / 'mesh.db'}",
        design_engine="embank.service.pipeline.engine:DesignPackageEngine",
    )
    frame = {"origin_x_m": 0.0, "origin_y_m": 0.0, "resolution_m": 0.5, "rows": 20, "cols": 20}
    try:
        with _client(server) as c:
            c.post("/v1/sites", json={"name": "plans", "frame": frame}).raise_for_status()
            flat = np.full((20, 20), 100.0, np.float32)
            c.post(
                "/v1/sites/plans/surveys", content=_npy(flat), params={"format": "npy"}
            ).raise_for_status()
            by_path = {"kind": "mesh_plans", "plans": [{"name": "p", "path": "/etc/passwd"}]}
            r = c.post("/v1/sites/plans/designs", json={"name": "x", "spec": by_path})
            assert r.status_code == 422 and "plans[0].path" in r.json()["detail"]
            # A 1 m high square mound, inline: 4 corner vertices at 101 m and 2 faces.
            square = {
                "name": "mound",
                "vertices": [[2, 2, 101], [8, 2, 101], [8, 8, 101], [2, 8, 101]],
                "faces": [[0, 1, 2], [0, 2, 3]],
            }
            inline = {"kind": "mesh_plans", "plans": [square]}
            r = c.post("/v1/sites/plans/designs", json={"name": "x", "spec": inline})
            # 6 m x 6 m x 1 m of fill with nothing to cut: it cannot balance, and says by how much.
            assert r.status_code == 422, r.text
            assert "cannot balance" in r.json()["detail"] and "+36.000 m3" in r.json()["detail"]
            assert c.get("/v1/sites/plans/designs").json() == []
    finally:
        server.stop()


def _npy(z: np.ndarray) -> bytes:
    out = io.BytesIO()
    np.save(out, z)
    return out.getvalue()
