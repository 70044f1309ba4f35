"""DesignClient against a real service (uvicorn on a socket, SQLite, the real design engine)."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from embank.clients.design_client import ApiError, DesignClient, SurveyFileError
from embank.design.revision import compute_revision
from embank.design.synthetic import s_curve_spec_doc
from embank.terrain.elevation_map import ElevationMap
from embank.terrain.frame import MapFrame
from embank.terrain.io import write_map
from embank.terrain.io.las import write_las
from embank.terrain.parts import Part
from tests.support.names import unique


def test_create_site_round_trips_the_frame(client):
    frame = MapFrame(100.0, 200.0, 0.5, 4, 6)
    name = unique("frame")
    created = client.create_site(name, frame, description="a test")
    assert created.frame.to_domain() == frame
    assert client.site(name).frame.to_domain() == frame
    assert name in [s.name for s in client.sites()]
    assert created.survey_count == 0
    assert (created.local_origin.x_m, created.local_origin.y_m) == (100.0, 200.0)  # the corner
    assert created.local_origin_default


def test_create_site_takes_a_local_origin(client):
    frame = MapFrame(2683100.0, 1247200.0, 0.2, 4, 6, crs="EPSG:2056")
    created = client.create_site(
        unique("origin"), frame, local_origin_m=(2683000.0, 1247150.25, 400.0)
    )
    origin = created.local_origin
    assert (origin.x_m, origin.y_m, origin.z_m) == (2683000.0, 1247150.25, 400.0)
    assert not created.local_origin_default


def test_upload_of_a_map_and_of_an_array_store_the_same_heights(client):
    frame = MapFrame(0.0, 0.0, 1.0, 2, 3)
    z = np.array([[1.0, 2.0, np.nan], [4.0, 5.0, 6.5]], dtype=np.float32)
    name = unique("upload")
    client.create_site(name, frame)
    from_map = client.upload_survey(name, ElevationMap(frame, z), source="manual")
    from_array = client.upload_survey(name, z, source="excavator")
    assert (from_map.input_format, from_array.input_format) == ("json", "npy")
    assert from_map.valid_share == pytest.approx(5 / 6)
    for survey in (from_map, from_array):
        assert client.survey_map(name, survey.id).equals(ElevationMap(frame, z))
    assert [s.id for s in client.surveys(name)] == [from_map.id, from_array.id]


def test_upload_of_files_by_suffix(client, tmp_path):
    frame = MapFrame(10.0, 20.0, 1.0, 2, 3)
    z = np.array([[1.0, 1.5, 2.0], [2.5, 3.0, 3.5]], dtype=np.float32)
    name = unique("files")
    client.create_site(name, frame)
    tif = write_map(ElevationMap(frame, z), tmp_path / "survey.tif")
    np.save(tmp_path / "survey.npy", z)
    # five points per cell, all at the cell's height: the lowest cluster's mean is that height
    x_m, y_m = frame.cell_centers()
    offsets = np.array([[0.0, 0.0], [0.2, 0.2], [-0.2, 0.2], [0.2, -0.2], [-0.2, -0.2]])
    xyz = np.concatenate(
        [np.c_[x_m.ravel() + dx, y_m.ravel() + dy, z.ravel()] for dx, dy in offsets]
    )
    laz = write_las(tmp_path / "survey.laz", xyz)
    for path, fmt in ((tif, "tif"), (tmp_path / "survey.npy", "npy"), (laz, "laz")):
        survey = client.upload_survey(name, path, source="drone")
        assert survey.input_format == fmt
        assert client.survey_map(name, survey.id).equals(ElevationMap(frame, z)), fmt


def test_upload_refuses_an_unknown_suffix_before_sending(client, tmp_path):
    (tmp_path / "survey.xyz.gz").write_bytes(b"nope")
    with pytest.raises(SurveyFileError, match="suffix"):
        client.upload_survey("any", tmp_path / "survey.xyz.gz")


def test_design_gets_a_balanced_first_revision(client, built):
    name, site_map, design = built
    assert design.latest_revision == 1
    revision = client.latest_revision(name, design.id)
    assert revision.number == 1 and revision.cause == "design" and revision.balanced
    assert revision.volumes["fill_m3"] == pytest.approx(1.05 * revision.volumes["cut_m3"], rel=1e-3)
    assert [r.number for r in client.revisions(name, design.id)] == [1]


def test_desired_map_is_the_same_in_every_map_format(client, built):
    name, site_map, design = built
    as_json = client.desired_map(name, design.id)
    assert as_json.frame == site_map.frame
    assert as_json.equals(client.desired_map(name, design.id, 1, format="npy"))
    assert np.array_equal(
        as_json.z_m, client.desired_map(name, design.id, format="tif").z_m, equal_nan=True
    )
    assert client.desired_map(name, design.id, format="png")[:8] == b"\x89PNG\r\n\x1a\n"
    assert b"<LandXML" in client.desired_map(name, design.id, format="landxml")[:2000]
    assert client.desired_map(name, design.id, format="glb")[:4] == b"glTF"
    assert client.picture(name, design.id, "section")[:8] == b"\x89PNG\r\n\x1a\n"


def test_latest_revision_waits_for_the_revision_of_a_new_survey(client, built):
    name, site_map, design = built
    before = client.latest_revision(name, design.id).number
    lowered = np.asarray(site_map.z_m) - 0.01
    uploader = threading.Timer(0.5, client.upload_survey, args=(name, lowered))
    uploader.start()
    try:
        revision = client.latest_revision(name, design.id, wait=60, after=before)
    finally:
        uploader.join()
    assert revision.number == before + 1 and revision.cause == "survey"
    progress = client.progress(name, design.id)
    assert progress.revision == revision.number
    assert 0.0 <= progress.moved_share <= 1.0
    error = client.error_map(name, design.id)
    assert error.frame == site_map.frame
    # The service's mean error covers the worked parts (swale, front face) of the revision;
    # the same design engine gives the part labels here.
    part = compute_revision(s_curve_spec_doc(), site_map, site_map.with_z(lowered)).part
    worked = np.isin(part, [Part.SWALE, Part.FRONT_FACE])
    worked_mean = float(np.nanmean(np.abs(error.z_m[worked])))
    assert worked_mean == pytest.approx(progress.mean_error_m, rel=1e-4)


def test_latest_revision_gives_none_when_nothing_newer_comes(client, built):
    name, _, design = built
    assert client.latest_revision(name, design.id, wait=1.0, after=10_000) is None
    with pytest.raises(ValueError, match="wait"):
        client.latest_revision(name, design.id, wait=-1)


def test_events_replay_the_site_history_in_order(client, built):
    name, _, design = built
    events = list(client.events(name, after=0, timeout_s=1.5))
    kinds = [e.kind for e in events]
    assert kinds[:3] == ["survey", "revision", "progress"]
    ids = [e.id for e in events]
    assert ids == sorted(ids) and len(set(ids)) == len(ids)
    first_revision = next(e for e in events if e.kind == "revision")
    assert first_revision.data["design_id"] == design.id and first_revision.data["number"] == 1


def test_errors_carry_the_problem_details(client):
    with pytest.raises(ApiError) as missing:
        client.site("no-such-site")
    assert missing.value.status == 404 and "no-such-site" in missing.value.detail
    name = unique("twice")
    client.create_site(name, MapFrame(0.0, 0.0, 1.0, 1, 1))
    with pytest.raises(ApiError) as twice:
        client.create_site(name, MapFrame(0.0, 0.0, 1.0, 1, 1))
    assert twice.value.status == 409


def test_tokens_scope_what_a_client_may_do(secured_service):
    url, admin_token = secured_service
    with DesignClient(url) as anonymous:
        with pytest.raises(ApiError) as no_token:
            anonymous.sites()
        assert no_token.value.status == 401
    with DesignClient(url, admin_token) as admin:
        scoped = unique("scoped")
        admin.create_site(scoped, MapFrame(0.0, 0.0, 1.0, 2, 2))
        viewer_token = admin.create_token("viewer", [scoped])
    with DesignClient(url, viewer_token) as viewer:
        assert [s.name for s in viewer.sites()] == [scoped]
        with pytest.raises(ApiError) as forbidden:
            viewer.create_site("other", MapFrame(0.0, 0.0, 1.0, 2, 2))
        assert forbidden.value.status == 403


def test_grasshopper_example_posts_a_survey_and_pulls_the_desired_mesh(
    client, built, service_url, tmp_path
):
    import os
    import subprocess
    import sys
    from pathlib import Path

    name, site_map, design = built
    survey = tmp_path / "survey.npy"
    np.save(survey, np.asarray(site_map.z_m) - 0.02)
    before = client.latest_revision(name, design.id).number
    script = Path(__file__).resolve().parents[3] / "examples" / "scripts" / "compas_grasshopper.py"
    env = {
        **os.environ,
        "EMBANK_URL": service_url,
        "EMBANK_SITE": name,
        "EMBANK_SURVEY": str(survey),
        "EMBANK_MESH_STEP": "1",
    }
    done = subprocess.run(
        [sys.executable, str(script)], env=env, capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    rows, cols = site_map.frame.shape
    assert done.stdout.startswith(
        f"revision {before + 1}: {rows * cols} vertices, {(rows - 1) * (cols - 1)} faces"
    )


def test_preview_moves_a_parameter_without_a_new_revision(client, built):
    from embank.clients.design_client import preview_map

    name, site_map, design = built
    before = client.revisions(name, design.id)
    same = client.preview(name, design.id)
    assert same.free_value == before[-1].free_value and same.desired is None
    wide = client.preview(name, design.id, {"crest.width_m": {"value": 1.2}}, with_map=True)
    assert wide.balanced and wide.free_value < same.free_value
    assert preview_map(wide).frame == site_map.frame
    assert client.revisions(name, design.id) == before
