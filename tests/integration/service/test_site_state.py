"""The site's fused state through the API: excavator windows and partial surveys fuse onto it,
designs re-balance on it (the real S-curve design), and implausible surveys are refused."""

from __future__ import annotations

import base64
import io
import json
from pathlib import Path

import httpx
import numpy as np
import pytest
from svc_helpers import PAD, make_site, map_json, ramp_map, start_server, upload

from embank.design.synthetic import sloping_site
from embank.terrain.elevation_map import ElevationMap
from embank.terrain.frame import MapFrame
from tests.support.polling import wait_until

# one pytest-xdist worker runs the module (--dist loadgroup): its module fixtures are made once
pytestmark = pytest.mark.xdist_group("site_state")
EXAMPLE = Path(__file__).resolve().parents[3] / "examples" / "s-curve.json"
RES_M = 0.2


@pytest.fixture(scope="module")
def real(tmp_path_factory):
    server = start_server(
        f"sqlite:///{tmp_path_factory.mktemp('state') / 'state.db'}",
        design_engine="embank.service.pipeline.engine:DesignPackageEngine",
        max_datum_offset_m=1.0,
    )
    with server.client(server.admin_token) as client:
        yield client
    server.stop()


@pytest.fixture(scope="module")
def checked(tmp_path_factory):
    """The stand-in engine with the datum check at its default (1 m)."""
    server = start_server(
        f"sqlite:///{tmp_path_factory.mktemp('plaus') / 'plaus.db'}", max_datum_offset_m=1.0
    )
    with server.client(server.admin_token) as client:
        yield client
    server.stop()


def _window(ground: ElevationMap, z: np.ndarray, row0: int, col0: int, rows: int, cols: int):
    """The excavator's robot-centric window: its own frame, starting at (row0, col0) of the site."""
    f = ground.frame
    frame = MapFrame(
        f.origin_x_m + col0 * f.resolution_m,
        f.origin_y_m + row0 * f.resolution_m,
        f.resolution_m,
        rows,
        cols,
    )
    return ElevationMap(frame, z[row0 : row0 + rows, col0 : col0 + cols])


def _s_curve_site(c: httpx.Client, name: str) -> tuple[ElevationMap, int]:
    """A site with a full drone survey of the sloping ground and the S-curve design on it."""
    ground = sloping_site(resolution_m=RES_M)
    f = ground.frame
    frame = {"origin_x_m": 0.0, "origin_y_m": 0.0, "resolution_m": RES_M, "rows": f.rows}
    make_site(c, name, {**frame, "cols": f.cols, "crs": None})
    assert upload(c, name, ground, source="drone").status_code == 201
    spec = json.loads(EXAMPLE.read_text())
    r = c.post(f"/v1/sites/{name}/designs", json={"name": "S-curve", "spec": spec})
    assert r.status_code == 201, r.text
    return ground, r.json()["id"]


def _revision(c: httpx.Client, site: str, design_id: int, number: int) -> tuple[dict, bytes]:
    """(summary without its own ids, desired map NPY bytes) of a revision, once it and its
    checks (a job after it: service.pipeline.revision_checks) exist."""
    r = c.get(
        f"/v1/sites/{site}/designs/{design_id}/revisions",
        params={"after": number - 1, "timeout": 30},
    )
    assert r.status_code == 200 and r.json() and r.json()[0]["number"] == number, r.text
    url = f"/v1/sites/{site}/designs/{design_id}/revisions/{number}"
    checked = lambda: c.get(url).json()["checks"]["state"] != "pending"  # noqa: E731
    assert wait_until(checked, deadline_s=60)
    summary = c.get(url).json()
    desired = c.get(
        f"/v1/sites/{site}/designs/{design_id}/revisions/{number}/desired",
        params={"format": "npy"},
    ).content
    keep = ("volumes", "free_value", "balanced", "imbalance_m3")
    kept = {k: summary[k] for k in keep}
    # the checks' headline says how the revision before drained: a relation, not the revision
    for relation in ("previous_drains", "stops_draining"):
        (kept["volumes"].get("checks") or {}).pop(relation, None)
    return kept, desired


def _npy(content: bytes) -> np.ndarray:
    return np.load(io.BytesIO(content), allow_pickle=False)


def test_a_window_showing_what_the_state_holds_gives_the_same_revision_bit_for_bit(real):
    ground, design_id = _s_curve_site(real, "same")
    window = _window(ground, ground.z_m, 30, 60, 40, 50)  # 10 m x 8 m
    assert upload(real, "same", window, source="excavator").status_code == 201
    first, first_desired = _revision(real, "same", design_id, 1)
    second, second_desired = _revision(real, "same", design_id, 2)
    assert second == first
    assert second_desired == first_desired


def test_windows_over_moved_soil_rebalance_exactly_like_a_full_survey_showing_it(real):
    """Window A shows a dug patch, window B (elsewhere) unchanged ground: B must not undo A
    (a partial map that fell back to the original terrain would say nothing was dug)."""
    ground, design_id = _s_curve_site(real, "windows")
    dug = ground.z_m.copy()
    dug[100:110, 20:40] -= np.float32(0.1)  # a pit of 200 cells
    assert upload(real, "windows", _window(ground, dug, 95, 15, 20, 30)).status_code == 201
    assert upload(real, "windows", _window(ground, dug, 20, 120, 40, 50)).status_code == 201
    after_a, desired_a = _revision(real, "windows", design_id, 2)
    after_b, desired_b = _revision(real, "windows", design_id, 3)
    assert after_b == after_a and desired_b == desired_a
    shown_m3 = float((ground.z_m - dug).astype(np.float64).sum()) * RES_M**2
    assert after_a["volumes"]["cut_so_far_m3"] == pytest.approx(shown_m3, rel=1e-9)
    assert after_a["volumes"]["fill_so_far_m3"] == 0.0
    # the same soil shown by a full survey of another site gives the same revision
    _, full_id = _s_curve_site(real, "full")
    assert upload(real, "full", ground.with_z(dug)).status_code == 201
    full, full_desired = _revision(real, "full", full_id, 2)
    assert full == after_a and full_desired == desired_a
    assert full["volumes"]["cut_so_far_m3"] != 0.0


def test_the_fused_state_downloads_with_the_survey_that_set_each_cell(real):
    ground, _ = _s_curve_site(real, "prov")
    dug = ground.z_m.copy()
    dug[40:50, 100:120] -= np.float32(0.2)
    drone = real.get("/v1/sites/prov/surveys").json()[0]["id"]
    window = real.post(
        "/v1/sites/prov/surveys",
        content=map_json(_window(ground, dug, 35, 95, 20, 30)),
        headers={"Content-Type": "application/json"},
        params={"source": "excavator"},
    ).json()["id"]
    got = real.get("/v1/sites/prov/state", params={"format": "npy"})
    assert got.headers["content-disposition"] == f'attachment; filename="prov-state{window}.npy"'
    state = _npy(got.content)
    assert np.array_equal(state.view(np.uint32), dug.view(np.uint32))
    got = real.get("/v1/sites/prov/state/provenance", params={"format": "npy"})
    assert got.headers["content-disposition"] == (
        f'attachment; filename="prov-state{window}-provenance.npy"'
    )
    ids = _npy(got.content)
    expected = np.full(ground.frame.shape, drone, dtype=np.int32)
    expected[35:55, 95:125] = window
    assert ids.dtype == np.int32 and np.array_equal(ids, expected)
    doc = real.get("/v1/sites/prov/state/provenance").json()
    decoded = np.frombuffer(base64.b64decode(doc["survey_id_b64"]), "<i4").reshape(ids.shape)
    assert np.array_equal(decoded, expected) and doc["latest_survey_id"] == window
    cells = {s["survey_id"]: (s["source"], s["cells"]) for s in doc["surveys"]}
    assert cells == {drone: ("drone", ids.size - 600), window: ("excavator", 600)}


def test_a_layer_of_another_resolution_sets_the_cells_it_covers(real):
    """A 0.4 m layer of constant height over cells [20, 40) x [40, 80) of the 0.2 m site."""
    ground, _ = _s_curve_site(real, "coarse")
    level = float(np.median(ground.z_m[20:40, 40:80]))
    layer = ElevationMap(MapFrame(8.0, 4.0, 0.4, 10, 20), np.full((10, 20), level, np.float32))
    assert upload(real, "coarse", layer, source="excavator").status_code == 201
    state = _npy(real.get("/v1/sites/coarse/state", params={"format": "npy"}).content)
    inner = state[21:39, 41:79]  # the cells whose bilinear neighbours all lie on the layer
    assert np.all(inner == np.float32(level))
    outside = np.ones(state.shape, dtype=bool)
    outside[20:40, 40:80] = False
    assert np.array_equal(state[outside].view(np.uint32), ground.z_m[outside].view(np.uint32))


def test_a_survey_at_a_datum_offset_is_refused_naming_the_median_and_recorded(checked, site_name):
    make_site(checked, site_name)
    assert upload(checked, site_name, ramp_map()).status_code == 201
    r = upload(checked, site_name, ramp_map(offset_m=-447.0))
    assert r.status_code == 422 and r.headers["content-type"] == "application/problem+json"
    body = r.json()
    assert body["type"].endswith("/survey-implausible")
    assert "median |dz|" in body["detail"] and "447.000 m" in body["detail"]
    assert "20 overlapping cells" in body["detail"] and "replaces_reference" in body["detail"]
    assert len(checked.get(f"/v1/sites/{site_name}/surveys").json()) == 1
    with checked.stream(
        "GET", f"/v1/sites/{site_name}/events", params={"after": 0, "max_events": 2}
    ) as stream:
        lines = [line for line in stream.iter_lines() if line.startswith(("event:", "data:"))]
    assert lines[2] == "event: survey_failed"
    failed = json.loads(lines[3].removeprefix("data: "))
    assert failed["median_abs_dz_m"] == 447.0 and failed["overlap_share"] == 1.0
    assert failed["source"] == "manual" and "447.000 m" in failed["error"]


def test_a_survey_that_replaces_the_reference_is_taken_as_it_is(checked, site_name):
    make_site(checked, site_name)
    assert upload(checked, site_name, ramp_map()).status_code == 201
    design = checked.post(
        f"/v1/sites/{site_name}/designs", json={"name": "d", "spec": {"pad": PAD}}
    ).json()
    moved = ramp_map(offset_m=-447.0)
    r = upload(checked, site_name, moved, replaces_reference="true")
    assert r.status_code == 201, r.text
    state = checked.get(f"/v1/sites/{site_name}/state", params={"format": "npy"})
    assert np.array_equal(_npy(state.content), moved.z_m)
    revision = checked.get(
        f"/v1/sites/{site_name}/designs/{design['id']}/revisions",
        params={"after": 1, "timeout": 20},
    ).json()[0]
    # the design is rebuilt on the new reference: nothing moved yet against it
    assert revision["free_value"] == pytest.approx(2.5 - 447.0, abs=1e-4)
    assert revision["volumes"]["cut_m3"] > 0


def test_a_survey_overlapping_the_state_too_little_is_refused(checked, site_name):
    make_site(checked, site_name)
    west = ramp_map().z_m.copy()
    west[:, 3:] = np.nan  # the state knows columns 0 to 2 (a reference knows half or more)
    assert upload(checked, site_name, ramp_map().with_z(west)).status_code == 201
    east = ramp_map().z_m.copy()
    east[:, :3] = np.nan  # 8 known cells, none of which the state knows
    r = upload(checked, site_name, ramp_map().with_z(east))
    assert r.status_code == 422
    assert "overlaps the site's known state by 0.0% of its 8 known cells" in r.json()["detail"]
    assert "below the minimum of 50.0%" in r.json()["detail"]
    # half of its cells known to the state is enough
    half = ramp_map().z_m.copy()
    half[:, :2] = np.nan
    half[:, 4:] = np.nan  # columns 2 (known) and 3 (new)
    assert upload(checked, site_name, ramp_map().with_z(half)).status_code == 201


def test_a_survey_that_sets_every_cell_stores_the_state_once(tmp_path, site_name):
    """The fused state after a survey that set every cell is that survey's map: it is read
    back from the survey's blob (the same bits), not stored a second time; a window's is."""
    from embank.service.storage import models
    from embank.service.storage.db import Database

    url = f"sqlite:///{tmp_path / 'once.db'}"
    server = start_server(url)
    ground = ramp_map()
    dug = ground.z_m.copy()
    dug[1:3, 2:4] -= np.float32(0.25)
    full = ground.with_z(ground.z_m - np.float32(0.125))
    states = []
    try:
        with server.client(server.admin_token) as c:
            make_site(c, site_name)
            for survey in (ground, _window(ground, dug, 1, 2, 2, 2), full):
                assert upload(c, site_name, survey).status_code == 201
                got = c.get(f"/v1/sites/{site_name}/state", params={"format": "npy"})
                states.append(_npy(got.content))
    finally:
        server.stop()
    expected = [ground.z_m, dug, full.z_m]
    for state, z in zip(states, expected, strict=True):
        assert np.array_equal(state.view(np.uint32), np.asarray(z, "<f4").view(np.uint32))
    db = Database(url)
    try:
        with db.read() as session:
            rows = session.query(models.Survey).order_by(models.Survey.id).all()
            stored = [(r.state_zlib is None, r.state_sha256 == r.z_sha256) for r in rows]
    finally:
        db.dispose()
    assert stored == [(True, True), (False, False), (True, True)]


def test_the_heights_a_revision_reads_are_the_fused_states_bit_for_bit(tmp_path, site_name):
    """store.state_map reads only the fused heights (not the provenance) of a survey whose
    state this process has not cached: the same bits as the whole state, for a full survey,
    a window and a survey over the window; a second read comes from the heights cache."""
    from embank.service.storage import models, store
    from embank.service.storage.db import Database
    from embank.service.storage.map_cache import MapCache

    url = f"sqlite:///{tmp_path / 'heights.db'}"
    server = start_server(url)
    ground = ramp_map()
    dug = ground.z_m.copy()
    dug[1:3, 2:4] -= np.float32(0.25)
    try:
        with server.client(server.admin_token) as c:
            make_site(c, site_name)
            for survey in (
                ground,
                _window(ground, dug, 1, 2, 2, 2),
                _window(ground, dug, 0, 0, 2, 2),
            ):
                assert upload(c, site_name, survey).status_code == 201
    finally:
        server.stop()
    db = Database(url)
    try:
        with db.read() as session:
            site = session.query(models.Site).one()
            frame = store.site_frame(site)
            rows = session.query(models.Survey).order_by(models.Survey.id).all()
            for row in rows:
                heights = MapCache()
                read = store.state_map(row, frame, MapCache(), heights)
                whole = store.survey_state(session, row, frame).elevation
                assert np.array_equal(read.z_m.view(np.uint32), whole.z_m.view(np.uint32))
                assert heights.get(row.id) is read
                assert store.state_map(row, frame, None, heights) is read
            assert np.array_equal(read.z_m, dug)  # the last state: both windows fused
    finally:
        db.dispose()
