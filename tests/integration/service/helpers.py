"""Small builders shared by the service tests."""

from __future__ import annotations

import time

import numpy as np

from schemas.maps import MapPayload
from terrain.elevation_map import ElevationMap
from terrain.frame import MapFrame

FRAME = {
    "origin_x_m": 0.0,
    "origin_y_m": 0.0,
    "resolution_m": 1.0,
    "rows": 4,
    "cols": 5,
    "crs": None,
}
PAD = {"min_x_m": 0.0, "min_y_m": 0.0, "max_x_m": 5.0, "max_y_m": 4.0}


def ramp_map(frame: dict = FRAME, *, offset_m: float = 0.0) -> ElevationMap:
    """z = x + offset on the frame (x of cell centres)."""
    f = MapFrame(**frame)
    return ElevationMap.from_function(f, lambda x, y: x + offset_m + 0 * y)


def map_json(elevation: ElevationMap) -> str:
    return MapPayload.from_domain(elevation).model_dump_json()


def make_site(client, name: str, frame: dict = FRAME) -> dict:
    r = client.post("/v1/sites", json={"name": name, "frame": frame})
    assert r.status_code == 201, r.text
    return r.json()


def upload(client, site: str, elevation: ElevationMap, **params):
    return client.post(
        f"/v1/sites/{site}/surveys",
        content=map_json(elevation),
        headers={"Content-Type": "application/json"},
        params=params,
    )


def wait_revision(client, site: str, design_id: int, number: int, timeout_s: float = 20.0) -> dict:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        r = client.get(
            f"/v1/sites/{site}/designs/{design_id}/revisions",
            params={"after": number - 1, "timeout": 5},
        )
        assert r.status_code == 200, r.text
        for rev in r.json():
            if rev["number"] == number:
                return rev
    raise AssertionError(f"revision {number} of design {design_id} did not appear")


def npy_bytes(z: np.ndarray) -> bytes:
    import io

    out = io.BytesIO()
    np.save(out, z)
    return out.getvalue()
