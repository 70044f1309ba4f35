"""Concurrent uploads through two service instances on one database: gapless revision numbers
in survey order, and events seen across instances (no state held in one process's memory)."""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor

import pytest
from svc_helpers import PAD, InProcessServer, make_site, ramp_map, upload

UPLOADS = 16
pytestmark = pytest.mark.both_databases  # SQLite's write lock; PostgreSQL's row locks


@pytest.fixture()
def second(server):
    """A second instance of the service on the server's database (its own hub, workers and
    caches)."""
    other = InProcessServer(server.app.state.ctx.settings)
    yield other
    other.stop()


def test_concurrent_uploads_to_one_design_give_gapless_numbers(server, second, admin, site_name):
    make_site(admin, site_name)
    upload(admin, site_name, ramp_map())
    design_id = admin.post(
        f"/v1/sites/{site_name}/designs", json={"name": "d", "spec": {"pad": PAD}}
    ).json()["id"]

    def send(i: int) -> tuple[int, float]:
        instance = (server, second)[i % 2]
        offset_m = 0.25 * (i + 1)
        with instance.client(server.admin_token) as c:
            r = upload(c, site_name, ramp_map(offset_m=offset_m))
            assert r.status_code == 201, r.text
            return r.json()["id"], offset_m

    with ThreadPoolExecutor(max_workers=8) as pool:
        offsets = dict(pool.map(send, range(UPLOADS)))
    survey_ids = sorted(offsets)
    with second.client(server.admin_token) as c:
        deadline = time.monotonic() + 60
        while True:
            revisions = c.get(
                f"/v1/sites/{site_name}/designs/{design_id}/revisions", params={"limit": 1000}
            ).json()
            if len(revisions) == UPLOADS + 1 or time.monotonic() > deadline:
                break
            c.get(
                f"/v1/sites/{site_name}/designs/{design_id}/revisions",
                params={"after": len(revisions), "timeout": 5},
            )
    assert [r["number"] for r in revisions] == list(range(1, UPLOADS + 2))
    # One revision per survey, in the order the surveys were accepted.
    assert [r["survey_id"] for r in revisions[1:]] == survey_ids
    # Each revision levels the pad at mean(x) = 2.5 m plus its own survey's offset.
    for revision in revisions[1:]:
        assert abs(revision["free_value"] - (2.5 + offsets[revision["survey_id"]])) < 1e-5
