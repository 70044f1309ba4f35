"""GET .../revisions/{n}/checks with the real design package: a straight swale on a plane
that falls 2 % along it and runs off the map edge drains, carries the storm, and the
report comes as JSON and as a PNG; the revision summary carries the counts."""

from __future__ import annotations

import io
import time

import httpx
import numpy as np
import pytest
from svc_helpers import start_server

from tests.support.swale_specs import swale_spec

RES_M, ROWS, COLS = 0.2, 50, 100  # 20 m x 10 m


def _npy(z: np.ndarray) -> bytes:
    out = io.BytesIO()
    np.save(out, z.astype(np.float32))
    return out.getvalue()


def plane_m(offset_m: float = 0.0) -> np.ndarray:
    """z = 100 - 0.02 x (x of the cell centres), rows north."""
    x = (np.arange(COLS) + 0.5) * RES_M
    return np.tile(100.0 - 0.02 * x + offset_m, (ROWS, 1))


# heading east down the plane; the swale (on the left, north) ends at the east map edge
SPEC = swale_spec([[3.0, 4.0], [19.95, 4.0]])


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    url = f"sqlite:///{tmp_path_factory.mktemp('checks') / 'checks.db'}"
    running = start_server(url, design_engine="embank.service.pipeline.engine:DesignPackageEngine")
    yield running
    running.stop()


def plane_design(c: httpx.Client) -> int:
    """The plane site, its survey and the straight design (revision 1); the design's id."""
    frame = {"origin_x_m": 0.0, "origin_y_m": 0.0, "resolution_m": RES_M}
    c.post("/v1/sites", json={"name": "plane", "frame": {**frame, "rows": ROWS, "cols": COLS}})
    c.post(
        "/v1/sites/plane/surveys", content=_npy(plane_m()), params={"format": "npy"}
    ).raise_for_status()
    r = c.post("/v1/sites/plane/designs", json={"name": "straight", "spec": SPEC})
    assert r.status_code == 201, r.text
    return r.json()["id"]


def checked_summary(c: httpx.Client, base: str, number: int, *, timeout_s: float = 60.0) -> dict:
    """The summary of revision `number` once its checks, which follow it, are no longer pending."""
    deadline = time.monotonic() + timeout_s
    while True:
        summary = c.get(f"{base}/{number}").json()
        if summary["checks"]["state"] != "pending" or time.monotonic() > deadline:
            return summary
        time.sleep(0.02)


def test_checks_of_a_draining_swale_as_json_and_png(server):
    with server.client(server.admin_token) as c:
        base = f"/v1/sites/plane/designs/{plane_design(c)}/revisions"
        summary = checked_summary(c, base, 1)
        assert summary["volumes"]["checks"]["drains"] is True
        assert summary["volumes"]["checks"]["flat_stretches"] == 0
        report = c.get(f"{base}/1/checks").json()
        swale = report["swale"]
        assert report["revision"] == 1 and report["previous_drains"] is None
        assert report["stops_draining"] is False
        # the swale bottom follows the terrain at the line: 2 % (bilinear on a plane, float32
        # heights near 100 m: 2e-3 % over 0.5 m), less in the last half metre at each end,
        # where the 1 m smoothing of the terrain along the line holds the end value
        grades = [s["grade_percent"] for s in swale["stations"]]
        assert grades[1:-1] == pytest.approx([2.0] * (len(grades) - 2), abs=5e-3)
        assert 1.5 < grades[0] < 2.0 and 1.5 < grades[-1] < 2.0
        assert swale["flat_stretches"] == [] and swale["drains"] is True
        assert swale["direction"] == "towards the end of the line"
        # Q = C i A = 0.5 x 72 mm/h (2e-5 m/s) x A; the capacity of the 1 m wide, 0.3 m deep
        # trapezoid (sides 20 and 30 deg) at 2 % with n = 0.03 is far larger
        assert swale["peak_flow_m3_s"] == pytest.approx(1e-5 * swale["catchment_m2"], rel=1e-3)
        assert swale["carries_design_storm"] is True
        faces = {f["face"]: f for f in report["stability"]["faces"]}
        assert report["stability"]["soil"] == "loam" and faces["front_face"]["slope_deg"] == 30.0
        png = c.get(f"{base}/1/checks", params={"format": "png"})
        assert png.status_code == 200 and png.content[:8] == b"\x89PNG\r\n\x1a\n"
        assert c.get(f"{base}/1/checks", headers={"Accept": "image/png"}).content[:4] == b"\x89PNG"
        assert c.get(f"{base}/9/checks").status_code == 404
        assert c.get(f"{base}/1/checks", params={"format": "tif"}).status_code == 422
        # a later survey (1 cm lower everywhere): revision 2 re-balances; its checks compare
        # with revision 1 and add the surveyed (built) surface
        r = c.post(
            "/v1/sites/plane/surveys", content=_npy(plane_m(-0.01)), params={"format": "npy"}
        )
        assert r.status_code == 201 and len(r.json()["jobs"]) == 1
        revs = c.get(base, params={"after": 1, "timeout": 30}).json()
        assert [v["number"] for v in revs] == [2]
        assert checked_summary(c, base, 2)["volumes"]["checks"]["drains"]
        second = c.get(f"{base}/2/checks").json()
        assert second["previous_drains"] is True and second["stops_draining"] is False
        assert second["built"]["surface"] == "built" and second["built"]["flat_stretches"] == []
