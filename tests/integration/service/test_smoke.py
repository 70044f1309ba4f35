"""The main loop through the app: site, survey, design, revisions on every survey; on SQLite
and on PostgreSQL (the whole-API pass)."""

from __future__ import annotations

import pytest
from svc_helpers import FRAME, PAD, make_site, ramp_map, upload, wait_revision

pytestmark = pytest.mark.both_databases


def test_design_rebalances_on_every_survey(admin, site_name):
    make_site(admin, site_name)
    assert upload(admin, site_name, ramp_map()).status_code == 201
    r = admin.post(f"/v1/sites/{site_name}/designs", json={"name": "pad", "spec": {"pad": PAD}})
    assert r.status_code == 201, r.text
    design = r.json()
    assert design["latest_revision"] == 1
    first = admin.get(f"/v1/sites/{site_name}/designs/{design['id']}/revisions/1").json()
    # z = x at cell centres 0.5..4.5: the balanced pad level (swell 1) is their mean, 2.5 m.
    assert abs(first["free_value"] - 2.5) < 1e-6
    assert first["cause"] == "design" and first["balanced"]
    assert upload(admin, site_name, ramp_map(offset_m=1.0)).status_code == 201
    second = wait_revision(admin, site_name, design["id"], 2)
    assert second["cause"] == "survey"
    assert abs(second["free_value"] - 3.5) < 1e-6


def test_progress_is_complete_when_the_survey_matches_the_desired_map(admin, site_name):
    import numpy as np

    from embank.schemas.maps import MapPayload

    make_site(admin, site_name)
    upload(admin, site_name, ramp_map())
    design_id = admin.post(
        f"/v1/sites/{site_name}/designs", json={"name": "pad", "spec": {"pad": PAD}}
    ).json()["id"]
    base = f"/v1/sites/{site_name}/designs/{design_id}"
    halfway = admin.get(f"{base}/progress").json()
    assert halfway["revision"] == 1 and halfway["moved_share"] == 0.0
    desired = MapPayload.model_validate_json(
        admin.get(f"{base}/revisions/1/desired").content
    ).to_domain()
    assert np.allclose(desired.z_m, 2.5)
    upload(admin, site_name, desired)  # the excavator built it exactly
    wait_revision(admin, site_name, design_id, 2)
    done = admin.get(f"{base}/progress").json()
    assert done == {
        "design_id": design_id,
        "revision": 2,
        "survey_id": done["survey_id"],
        "moved_share": 1.0,
        "mean_error_m": 0.0,
        "mean_error_by_part_m": {"front_face": 0.0},
        "p95_abs_error_m": 0.0,
        "error_cells": 20,
    }
    error = MapPayload.model_validate_json(
        admin.get(f"{base}/progress/error-map").content
    ).to_domain()
    assert np.array_equal(error.z_m, np.zeros((4, 5), np.float32))


def test_moved_share_counts_the_footprint_only_and_ignores_survey_noise(admin, site_name):
    """Pad on x in [0, 3] of the z = x ramp (level 1.5): a survey half-way there on the pad,
    with survey noise and a spoil heap beside it, has moved half of the pad's volume."""
    import numpy as np
    import pytest

    from embank.terrain.elevation_map import ElevationMap

    make_site(admin, site_name)
    original = ramp_map()
    upload(admin, site_name, original)
    pad = {**PAD, "max_x_m": 3.0}
    design_id = admin.post(
        f"/v1/sites/{site_name}/designs", json={"name": "pad", "spec": {"pad": pad}}
    ).json()["id"]
    x = original.z_m  # z = x at the cell centres
    on_pad = x < 3.0
    half_way = np.where(on_pad, (x + 1.5) / 2, x)
    rng = np.random.default_rng(7)
    half_way = half_way + np.where(on_pad, 0.0, rng.uniform(-0.04, 0.04, x.shape))
    half_way[0, 4] += 1.0  # a spoil heap beside the pad
    upload(admin, site_name, ElevationMap(original.frame, half_way.astype(np.float32)))
    second = wait_revision(admin, site_name, design_id, 2)
    assert abs(second["free_value"] - 1.5) < 1e-6  # the half-way pad still balances at 1.5
    assert second["moved_share"] == pytest.approx(0.5, abs=1e-6)
    progress = admin.get(f"/v1/sites/{site_name}/designs/{design_id}/progress").json()
    assert progress["moved_share"] == pytest.approx(0.5, abs=1e-6)


def test_error_is_averaged_over_the_pad_not_the_whole_site(admin, site_name):
    """Pad on x in [0, 3] (12 of the 20 cells): a survey 2 m high off the pad and 2 m +- 0.1 m
    in a checkerboard on it. The pad balances at 2 m, so the desired map is flat at 2 m and the
    error is 0.1 m on each pad cell and 0 off it: the mean is 0.1 m, not 12/20 of it."""
    import numpy as np
    import pytest

    from embank.terrain.elevation_map import ElevationMap

    make_site(admin, site_name)
    original = ramp_map()
    upload(admin, site_name, original)
    pad = {**PAD, "max_x_m": 3.0}
    design_id = admin.post(
        f"/v1/sites/{site_name}/designs", json={"name": "pad", "spec": {"pad": pad}}
    ).json()["id"]
    rows, cols = np.indices(original.z_m.shape)
    checker = np.where((rows + cols) % 2 == 0, 0.1, -0.1)
    survey = np.where(original.z_m < 3.0, 2.0 + checker, 2.0).astype(np.float32)
    upload(admin, site_name, ElevationMap(original.frame, survey))
    second = wait_revision(admin, site_name, design_id, 2)
    assert abs(second["free_value"] - 2.0) < 1e-6
    progress = admin.get(f"/v1/sites/{site_name}/designs/{design_id}/progress").json()
    for summary in (second, progress):
        assert summary["mean_error_m"] == pytest.approx(0.1, abs=1e-6)
        assert summary["p95_abs_error_m"] == pytest.approx(0.1, abs=1e-6)
        assert summary["mean_error_by_part_m"] == {"front_face": pytest.approx(0.1, abs=1e-6)}
    assert progress["error_cells"] == 12


def test_archived_designs_get_no_new_revisions(admin, site_name):
    make_site(admin, site_name)
    upload(admin, site_name, ramp_map())
    design_id = admin.post(
        f"/v1/sites/{site_name}/designs", json={"name": "pad", "spec": {"pad": PAD}}
    ).json()["id"]
    r = admin.patch(f"/v1/sites/{site_name}/designs/{design_id}", json={"state": "archived"})
    assert r.status_code == 200 and r.json()["state"] == "archived"
    survey = upload(admin, site_name, ramp_map(offset_m=1.0)).json()
    assert survey["jobs"] == []
    assert admin.get(f"/v1/sites/{site_name}/designs", params={"state": "active"}).json() == []
    assert admin.get(f"/v1/sites/{site_name}/designs/{design_id}").json()["latest_revision"] == 1


def test_taken_at_with_an_offset_reads_back_as_the_same_instant_in_utc(admin, site_name):
    make_site(admin, site_name)
    survey = upload(
        admin, site_name, ramp_map(), taken_at="2021-06-01T10:00:00+02:00", source="drone"
    ).json()
    again = admin.get(f"/v1/sites/{site_name}/surveys/{survey['id']}").json()
    assert again["taken_at"] in ("2021-06-01T08:00:00Z", "2021-06-01T08:00:00+00:00")
    assert again["source"] == "drone"


def test_nul_characters_are_refused_by_name_not_by_the_database(admin, site_name):
    make_site(admin, site_name)
    cases = [
        (f"/v1/sites/{site_name}/designs", {"name": "a\x00b", "spec": {"pad": PAD}}, "name"),
        (
            f"/v1/sites/{site_name}/designs",
            {"name": "ok", "spec": {"pad": PAD, "note": "\x00"}},
            "spec.note",
        ),
        (
            "/v1/sites",
            {"name": site_name + "-2", "frame": dict(FRAME, crs="\x00"), "description": ""},
            "crs",
        ),
        ("/v1/tokens", {"role": "viewer", "sites": ["*"], "label": "\x00"}, "label"),
    ]
    for url, body, field in cases:
        r = admin.post(url, json=body)
        assert (
            r.status_code == 422 and "NUL" in r.json()["detail"] and field in r.json()["detail"]
        ), r.text
    assert admin.get(f"/v1/sites/{site_name}/designs").json() == []
    assert admin.get("/v1/sites/bad%20name").status_code == 422


def test_numbers_too_large_for_json_are_refused_by_name(admin, site_name):
    make_site(admin, site_name)
    body = '{"name": "d", "spec": {"pad": {"min_x_m": 0, "min_y_m": 0, "max_x_m": 5, "max_y_m": 4}, "k": 1e400}}'
    r = admin.post(
        f"/v1/sites/{site_name}/designs", content=body, headers={"Content-Type": "application/json"}
    )
    assert r.status_code == 422 and "spec.k must be a finite number" in r.json()["detail"], r.text
