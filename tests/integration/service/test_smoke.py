"""The main loop over a real socket: site, survey, design, revisions on every survey."""

from __future__ import annotations

from svc_helpers import PAD, make_site, ramp_map, upload, wait_revision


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
