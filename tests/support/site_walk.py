"""A site's walk through a running design service over plain HTTP, and the ground it walks on.

The tests of the house (the installed package, the container) run `embank serve` in a place
the test process cannot import from, so they talk to it with httpx only: a site on a small
frame, one survey, the shipped S-curve design, its revision 1; then, maybe after a restart,
read it all back.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import httpx
import numpy as np

from tests.support.polling import wait_until

SITE_SIZE_M = (36.0, 30.0)  # x, y: the frame of the S-curve example (examples/s-curve.json)
RESOLUTION_M = 0.25  # 144 x 120 cells: coarse enough to keep the tests fast


def ground_m(x_m, y_m) -> np.ndarray:
    """The test ground: a plane rising to the north-west (the swale side of the S-curve)."""
    return 450.0 - 0.04 * np.asarray(x_m) + 0.03 * np.asarray(y_m)


def survey_points(*, per_cell: int = 6, noise_m: float = 0.01, seed: int = 0) -> np.ndarray:
    """(N, 3) points, per_cell at random in each cell of the frame, with Gaussian height noise."""
    rng = np.random.default_rng(seed)
    cols, rows = (round(s / RESOLUTION_M) for s in SITE_SIZE_M)
    col, row = (np.repeat(i.ravel(), per_cell) for i in np.meshgrid(range(cols), range(rows)))
    x = (col + rng.uniform(0.0, 1.0, col.size)) * RESOLUTION_M
    y = (row + rng.uniform(0.0, 1.0, row.size)) * RESOLUTION_M
    return np.c_[x, y, ground_m(x, y) + rng.normal(0.0, noise_m, x.size)]


def write_xyz(path: Path, points: np.ndarray) -> Path:
    np.savetxt(path, points, fmt="%.4f")
    return path


def write_survey_tif(path: Path) -> Path:
    """The test ground as a GeoTIFF on the site frame (written with the repository's embank)."""
    from embank.terrain.elevation_map import ElevationMap
    from embank.terrain.io import write_map

    elevation = ElevationMap.from_function(site_frame(), ground_m)
    return write_map(elevation, path)


def site_frame():
    from embank.terrain.frame import MapFrame

    cols, rows = (round(s / RESOLUTION_M) for s in SITE_SIZE_M)
    return MapFrame(0.0, 0.0, RESOLUTION_M, rows, cols)


def frame_doc() -> dict:
    cols, rows = (round(s / RESOLUTION_M) for s in SITE_SIZE_M)
    return {
        "origin_x_m": 0.0,
        "origin_y_m": 0.0,
        "resolution_m": RESOLUTION_M,
        "rows": rows,
        "cols": cols,
    }


@dataclass(frozen=True)
class Walk:
    """What the walk created: the site, its survey, the design and revision 1 as served."""

    site: str
    survey_id: int
    design_id: int
    revision: dict


def _ok(response: httpx.Response, status: int = 200) -> dict | list:
    assert response.status_code == status, (
        f"{response.request.method} {response.request.url}: {response.status_code} {response.text[:500]}"
    )
    return response.json()


def walk(base_url: str, *, site: str, survey: Path, spec: dict) -> Walk:
    """Create the site, upload the survey (GeoTIFF), create the design; check revision 1."""
    with httpx.Client(base_url=base_url, timeout=120) as http:
        assert _ok(http.get("/healthz"))
        for path in ("/", "/web/app.js", "/web/maps.js", "/web/style.css"):  # package data
            page = http.get(path)
            assert page.status_code == 200 and len(page.content) > 500, (path, page.status_code)
        created = _ok(http.post("/v1/sites", json={"name": site, "frame": frame_doc()}), 201)
        assert created["name"] == site and created["frame"]["cols"] == frame_doc()["cols"]
        uploaded = _ok(
            http.post(
                f"/v1/sites/{site}/surveys",
                content=survey.read_bytes(),
                params={"source": "drone"},
                headers={"Content-Type": "image/tiff"},
            ),
            201,
        )
        assert uploaded["valid_share"] == 1.0, uploaded
        design = _ok(
            http.post(f"/v1/sites/{site}/designs", json={"name": "s-curve", "spec": spec}), 201
        )
        assert design["original_survey_id"] == uploaded["id"], design
        revision = latest_revision(http, site, design["id"])
    check_revision(revision, spec)
    return Walk(site, uploaded["id"], design["id"], revision)


def latest_revision(http: httpx.Client, site: str, design_id: int, *, timeout_s: float = 60):
    """The design's newest revision, waiting for the first one."""
    url = f"/v1/sites/{site}/designs/{design_id}/revisions/latest"
    wait_until(lambda: http.get(url).status_code != 404, deadline_s=timeout_s, poll_s=0.2)
    return _ok(http.get(url))


def check_revision(revision: dict, spec: dict) -> None:
    """Revision 1 of the S-curve on the test ground: balanced, with sensible volumes."""
    volumes = revision["volumes"]
    swell = spec["soil"]["swell_factor"]
    low, high = spec["balance"]["bounds"]
    assert revision["number"] == 1 and revision["balanced"], revision
    assert revision["free_parameter"] == spec["balance"]["free_parameter"]
    assert low < revision["free_value"] < high
    assert volumes["swell_factor"] == swell
    # a 20 m embankment of some 0.5 m: tens of m3, fill placed = swell x cut (bank)
    assert 5.0 < volumes["cut_m3"] < 200.0, volumes
    assert abs(volumes["fill_m3"] - swell * volumes["cut_m3"]) < 0.02 * volumes["fill_m3"]
    assert abs(revision["imbalance_m3"]) < 0.02 * volumes["fill_m3"]


def read_back(base_url: str, done: Walk) -> None:
    """Everything the walk created is still served, revision 1 unchanged."""
    with httpx.Client(base_url=base_url, timeout=60) as http:
        assert done.site in [s["name"] for s in _ok(http.get("/v1/sites"))]
        site = _ok(http.get(f"/v1/sites/{done.site}"))
        assert site["survey_count"] == 1 and site["latest_survey_id"] == done.survey_id
        survey = _ok(http.get(f"/v1/sites/{done.site}/surveys/{done.survey_id}"))
        assert survey["valid_share"] == 1.0
        base = f"/v1/sites/{done.site}/designs/{done.design_id}"
        assert _ok(http.get(base))["latest_revision"] == 1
        again = _ok(http.get(f"{base}/revisions/1"))
        for key in ("free_value", "imbalance_m3", "balanced"):
            assert again[key] == done.revision[key], key
        # the design checks run as a job after the revision and write their headline into
        # its volumes: "pending" when the walk read them may be "done" now
        assert _without_checks(again["volumes"]) == _without_checks(done.revision["volumes"])
        desired = http.get(f"{base}/revisions/1/desired", params={"format": "tif"})
        assert desired.status_code == 200 and desired.content[:4] in (b"II*\x00", b"MM\x00*")


def _without_checks(volumes: dict) -> dict:
    return {k: v for k, v in volumes.items() if k != "checks"}
