"""Plausible heights (terrain.plausibility) for every way a survey arrives: an absurd cell, a
spike or a mostly unknown first map is refused with a 422 naming the rule and its figure
over HTTP, and over ROS with the reason in /readyz; nothing is stored, and later good
surveys revise the design, balanced and finite, as before."""

from __future__ import annotations

import math

import numpy as np
import pytest
from svc_helpers import PAD, make_site, npy_bytes, ramp_map, start_server, upload

from embank.terrain.elevation_map import ElevationMap
from tests.support.polling import wait_until

pytestmark = pytest.mark.both_databases
PROBLEM = "application/problem+json"


def npy_upload(client, site: str, z: np.ndarray, **params):
    return client.post(
        f"/v1/sites/{site}/surveys",
        content=npy_bytes(z.astype(np.float32)),
        headers={"Content-Type": "application/x-npy"},
        params=params,
    )


def with_cell(z: np.ndarray, row: int, col: int, height_m: float) -> np.ndarray:
    out = z.astype(np.float32)
    out[row, col] = height_m
    return out


def known_only(share_cells: int) -> np.ndarray:
    """The ramp with its first share_cells cells (row-major) known, the rest NaN."""
    z = ramp_map().z_m.copy()
    z.ravel()[share_cells:] = np.nan
    return z


def assert_refused(r, rule: str, *figures: str) -> str:
    assert r.status_code == 422, r.text
    assert r.headers["content-type"] == PROBLEM
    body = r.json()
    assert body["type"].endswith("/survey-implausible") and body["status"] == 422
    assert body["detail"].startswith(f"{rule}: "), body["detail"]
    for figure in figures:
        assert figure in body["detail"], body["detail"]
    return body["detail"]


def survey_count(client, site: str) -> int:
    return len(client.get(f"/v1/sites/{site}/surveys").json())


def failed_events(server, site: str) -> list[dict]:
    """The site's survey_failed payloads, oldest first (read from its database)."""
    from sqlalchemy import select

    from embank.service.storage import models

    with server.app.state.ctx.db.read() as session:
        rows = session.execute(
            select(models.Event.payload)
            .join(models.Site, models.Site.id == models.Event.site_id)
            .where(models.Site.name == site, models.Event.kind == "survey_failed")
            .order_by(models.Event.id)
        )
        return [dict(payload) for payload in rows.scalars()]


def assert_balanced_revision(client, site: str, design_id: int, number: int, level_m: float):
    """Revision number of the pad design: balanced at level_m, every figure finite."""
    rev = client.get(
        f"/v1/sites/{site}/designs/{design_id}/revisions",
        params={"after": number - 1, "timeout": 20},
    ).json()[0]
    assert rev["number"] == number and rev["balanced"] is True
    assert rev["free_value"] == pytest.approx(level_m, abs=1e-4)
    figures = [rev["imbalance_m3"], *(v for v in rev["volumes"].values() if isinstance(v, float))]
    assert all(math.isfinite(v) for v in figures) and abs(rev["imbalance_m3"]) < 1e-3


# --- over HTTP ----------------------------------------------------------------------------
def test_a_3e38_cell_on_a_surveyed_site_is_refused_and_the_design_stays_balanced(
    server, admin, site_name
):
    make_site(admin, site_name)
    assert npy_upload(admin, site_name, ramp_map().z_m).status_code == 201
    design = admin.post(f"/v1/sites/{site_name}/designs", json={"name": "d", "spec": {"pad": PAD}})
    design_id = design.json()["id"]
    r = npy_upload(admin, site_name, with_cell(ramp_map(offset_m=0.5).z_m, 1, 2, 3e38))
    detail = assert_refused(
        r,
        "height bounds",
        "cell (1, 2) at 3.0e+38 m lies 3.0e+38 m above the plausible heights "
        "-99.500 .. 104.500 m (1 cell outside)",
    )
    assert survey_count(admin, site_name) == 1
    [failed] = failed_events(server, site_name)
    assert failed["error"] == detail and failed["overlap_share"] == 1.0
    assert npy_upload(admin, site_name, ramp_map(offset_m=0.5).z_m).status_code == 201
    assert_balanced_revision(admin, site_name, design_id, 2, level_m=3.0)


def test_heights_of_1e30_are_refused_even_as_a_new_reference(server, admin, site_name):
    make_site(admin, site_name)
    assert upload(admin, site_name, ramp_map()).status_code == 201
    absurd = np.full(ramp_map().z_m.shape, 1e30, np.float32)
    r = npy_upload(admin, site_name, absurd, replaces_reference="true")
    assert_refused(
        r,
        "height bounds",
        "at 1.0e+30 m lies 1.0e+30 m above the plausible heights -12000.000 .. 12000.000 m "
        "(20 cells outside)",
    )
    assert survey_count(admin, site_name) == 1
    [failed] = failed_events(server, site_name)
    assert failed["overlap_share"] == 1.0 and failed["source"] == "manual"
    # a new reference at another datum, within the earth's heights, is still taken
    moved = ramp_map(offset_m=-447.0)
    assert upload(admin, site_name, moved, replaces_reference="true").status_code == 201


def test_a_spike_in_a_first_survey_is_refused_naming_its_cell_and_limit(server, admin, site_name):
    make_site(admin, site_name)
    r = npy_upload(admin, site_name, with_cell(ramp_map().z_m, 2, 3, 1000.0))
    assert_refused(
        r,
        "spike",
        "cell (2, 3) at 1000.000 m stands 995.500 m above the highest of its 8 known "
        "neighbours (4.500 m), beyond the limit of 20.000 m",
        "20 x the survey's median step of 1.000 m",
    )
    assert survey_count(admin, site_name) == 0
    [failed] = failed_events(server, site_name)  # a first survey: no state to overlap
    assert failed["overlap_share"] is None and failed["median_abs_dz_m"] is None
    assert upload(admin, site_name, ramp_map()).status_code == 201
    # within the site's bounds (up to 104.5 m) a lone cell of 60 m is still a spike
    r = npy_upload(admin, site_name, with_cell(ramp_map().z_m, 1, 1, 60.0))
    assert_refused(r, "spike", "cell (1, 1) at 60.000 m stands 57.500 m above")
    assert survey_count(admin, site_name) == 1


@pytest.mark.parametrize(
    ("known", "figure"),
    [
        (0, "the map knows 0 of the site's 20 cells (0.0%)"),
        (1, "knows 1 of the site's 20 cells (5.0%)"),
    ],
    ids=["all-nan", "95%-nan"],
)
def test_a_mostly_unknown_first_survey_cannot_become_the_reference(admin, site_name, known, figure):
    make_site(admin, site_name)
    r = npy_upload(admin, site_name, known_only(known))
    assert r.status_code == 422 and r.headers["content-type"] == PROBLEM
    if known:
        assert_refused(r, "reference coverage", figure, "below the 50.0% a reference must know")
    else:  # refused as it is decoded already
        assert "every cell is NaN" in r.json()["detail"]
    assert survey_count(admin, site_name) == 0
    # the good survey after it is the reference, and a later one fuses onto it
    assert upload(admin, site_name, ramp_map()).status_code == 201
    later = upload(admin, site_name, ramp_map(offset_m=0.25))
    assert later.status_code == 201, later.text
    assert survey_count(admin, site_name) == 2


def test_a_half_known_first_survey_may_be_the_reference(admin, site_name):
    make_site(admin, site_name)
    assert npy_upload(admin, site_name, known_only(10)).status_code == 201


def test_a_sites_own_height_margin_bounds_its_surveys(admin, site_name):
    r = admin.post(
        "/v1/sites",
        json={
            "name": site_name,
            "frame": {
                "origin_x_m": 0.0,
                "origin_y_m": 0.0,
                "resolution_m": 1.0,
                "rows": 4,
                "cols": 5,
            },
            "height_margin_m": 5.0,
        },
    )
    assert r.status_code == 201 and r.json()["height_margin_m"] == 5.0, r.text
    assert upload(admin, site_name, ramp_map()).status_code == 201
    low = ramp_map().z_m.copy()
    low[:, 0] = -4.4  # 4.9 m below the site's lowest known height: within 5 m
    assert npy_upload(admin, site_name, low).status_code == 201
    lower = with_cell(low, 0, 0, -10.0)  # the state now reaches -4.4 m: -9.4 m is the bound
    assert_refused(
        npy_upload(admin, site_name, lower),
        "height bounds",
        "cell (0, 0) at -10.000 m lies 0.600 m below the plausible heights -9.400 .. 9.500 m",
    )
    # a PATCH back to the service's margin (100 m) takes it; a PATCH leaves out what it omits
    patched = admin.patch(f"/v1/sites/{site_name}", json={"height_margin_m": None})
    assert patched.status_code == 200 and patched.json()["height_margin_m"] is None
    assert patched.json()["local_origin_default"] is True
    assert npy_upload(admin, site_name, lower).status_code == 201
    bad = admin.patch(f"/v1/sites/{site_name}", json={"height_margin_m": 0})
    assert bad.status_code == 422 and "height_margin_m" in bad.text


def test_a_3e38_point_from_grasshopper_is_refused_the_same_way(server, admin, site_name):
    from embank.schemas.hops import solve_request

    make_site(admin, site_name)
    assert upload(admin, site_name, ramp_map()).status_code == 201
    x, y = ramp_map().frame.cell_centers()
    z = with_cell(ramp_map(offset_m=0.5).z_m, 1, 2, 3e38)
    inputs = {
        "token": ("Text", [server.admin_token]),
        "site": ("Text", [site_name]),
        "points": ("Point", np.c_[x.ravel(), y.ravel(), z.ravel()].tolist()),
    }
    with server.client() as plain:
        r = plain.post("/solve", json=solve_request("/hops/upload_survey", inputs))
    assert r.status_code == 200  # Hops answers its errors in the body
    assert r.json()["errors"] == [
        "Survey implausible: height bounds: cell (1, 2) at 3.0e+38 m lies 3.0e+38 m above the "
        "plausible heights -99.500 .. 104.500 m (1 cell outside)"
    ]
    assert survey_count(admin, site_name) == 1


# --- over ROS -----------------------------------------------------------------------------
@pytest.fixture()
def ros_server(own_db_url, site_name):
    """The app with a ROS link for site_name over the local rosbridge relay, and a machine's
    client on it."""
    from embank.bridge.relay import RelayThread
    from embank.bridge.ros_client import RosClient

    relay = RelayThread().start()
    server = start_server(own_db_url, rosbridge_url=relay.url, rosbridge_site=site_name)
    excavator = RosClient(relay.url).start()
    try:
        assert excavator.wait_connected()
        yield server, excavator
    finally:
        excavator.stop()
        server.stop()
        relay.stop()


def deliver(excavator, elevation: ElevationMap, seen) -> None:
    """Publish the map until seen() holds (the link takes one map a second and drops the
    others: a map published too soon is sent again)."""
    for _ in range(20):
        excavator.publish_map("/excavator/elevation_map", {"elevation": elevation})
        if wait_until(seen, deadline_s=1.5):
            return
    raise AssertionError("the map was never taken")


def test_machine_maps_are_held_to_the_same_rules(ros_server, site_name):
    server, excavator = ros_server
    frame = ramp_map().frame
    with server.client(server.admin_token) as c:
        assert wait_until(lambda: c.get("/readyz").status_code == 200, deadline_s=20)
        make_site(c, site_name)
        ros = lambda: c.get("/readyz").json()["checks"]["ros"]  # noqa: E731
        error = lambda: ros()["last_error"] or ""  # noqa: E731

        def refused(z: np.ndarray, *figures: str) -> None:
            deliver(excavator, ElevationMap(frame, z), lambda: all(f in error() for f in figures))

        # as the site's first map: all unknown, 95 % unknown, a spike, an absurd height
        refused(known_only(0), "reference coverage: the map knows 0 of the site's 20 cells")
        refused(known_only(1), "reference coverage: the map knows 1 of the site's 20 cells")
        refused(with_cell(ramp_map().z_m, 2, 3, 1000.0), "spike: cell (2, 3) at 1000.000 m")
        refused(with_cell(ramp_map().z_m, 0, 0, 3e38), "height bounds: cell (0, 0) at 3.0e+38 m")
        assert survey_count(c, site_name) == 0 and ros()["received"] == 0
        failed = failed_events(server, site_name)
        assert {e["error"].split(":")[0] for e in failed} == {
            "reference coverage",
            "spike",
            "height bounds",
        }
        assert {e["source"] for e in failed} == {"excavator"}

        # a good map becomes the reference; an absurd cell onto it is refused again
        deliver(excavator, ramp_map(), lambda: survey_count(c, site_name) >= 1)
        stored = survey_count(c, site_name)
        design = c.post(f"/v1/sites/{site_name}/designs", json={"name": "d", "spec": {"pad": PAD}})
        design_id = design.json()["id"]
        deliver(
            excavator,
            ElevationMap(frame, with_cell(ramp_map(offset_m=0.5).z_m, 1, 2, 3e38)),
            lambda: "-99.500 .. 104.500 m" in error(),
        )
        assert survey_count(c, site_name) == stored
        # HTTP uploads still work on the site the machine surveyed first
        r = upload(c, site_name, ramp_map(offset_m=0.5))
        assert r.status_code == 201, r.text
        assert survey_count(c, site_name) == stored + 1
        assert_balanced_revision(c, site_name, design_id, 2, level_m=3.0)
