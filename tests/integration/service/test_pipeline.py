"""The pipeline's entry points called directly, as the designer routes and the ROS link will:
a spec change revises through a job carrying the spec; a refused spec changes nothing."""

from __future__ import annotations

import httpx
import pytest
from sqlalchemy import event
from svc_helpers import PAD, make_site, ramp_map, start_server, upload

from embank.service.errors import DesignRejected
from embank.service.storage import models


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    server = start_server(f"sqlite:///{tmp_path_factory.mktemp('pipe') / 'pipe.db'}")
    yield server
    server.stop()


def _client(server) -> httpx.Client:
    return server.client(server.admin_token)


def _pad_design(c: httpx.Client, site_name: str) -> int:
    """A site with the ramp survey and a pad design on it (revision 1); the design's id."""
    make_site(c, site_name)
    upload(c, site_name, ramp_map())
    r = c.post(f"/v1/sites/{site_name}/designs", json={"name": "d", "spec": {"pad": PAD}})
    return r.json()["id"]


def test_a_spec_change_makes_the_next_revision_and_the_design_takes_the_spec(served, site_name):
    pipeline = served.app.state.ctx.pipeline
    with _client(served) as c:
        design_id = _pad_design(c, site_name)
        narrow = {"pad": {**PAD, "max_x_m": 2.0}}  # cells with x = 0.5, 1.5: level 1.0 m
        outcome = pipeline.accept_spec(site_name, design_id, narrow)
        assert (outcome.kind, outcome.number) == ("revised", 2)
        design = c.get(f"/v1/sites/{site_name}/designs/{design_id}").json()
        assert design["spec"] == narrow and design["latest_revision"] == 2
        revision = c.get(f"/v1/sites/{site_name}/designs/{design_id}/revisions/2").json()
        assert revision["cause"] == "spec" and revision["free_value"] == pytest.approx(1.0)


def test_a_spec_job_is_inserted_claimed_so_no_worker_takes_it_from_the_request(served, site_name):
    """The server's worker polls beside the request: a spec job committed as pending first
    was sometimes taken by it, and the request answered 'queued' (seen in a full run)."""
    pipeline = served.app.state.ctx.pipeline
    inserted: list[tuple[str, str, str | None]] = []

    def record(mapper, connection, job):
        inserted.append((job.cause, job.state, job.lease_owner))

    with _client(served) as c:
        design_id = _pad_design(c, site_name)
        event.listen(models.Job, "before_insert", record)
        try:
            outcome = pipeline.accept_spec(site_name, design_id, {"pad": {**PAD, "max_x_m": 3.0}})
        finally:
            event.remove(models.Job, "before_insert", record)
    assert (outcome.kind, outcome.number) == ("revised", 2)
    [(cause, state, owner)] = inserted
    assert (cause, state) == ("spec", "running") and ":spec:" in owner


def test_a_spec_that_cannot_be_made_is_refused_and_the_design_keeps_its_spec(served, site_name):
    pipeline = served.app.state.ctx.pipeline
    with _client(served) as c:
        design_id = _pad_design(c, site_name)
        off_site = {"pad": {"min_x_m": 50.0, "min_y_m": 50.0, "max_x_m": 60.0, "max_y_m": 60.0}}
        outcome = pipeline.accept_spec(site_name, design_id, off_site)
        assert outcome.kind == "refused"
        assert outcome.reason == (
            "the design cannot be recomputed: pad covers no known cell of the survey"
        )
        design = c.get(f"/v1/sites/{site_name}/designs/{design_id}").json()
        assert design["spec"] == {"pad": PAD} and design["latest_revision"] == 1
        with pytest.raises(DesignRejected, match="spec: pad.min_x_m must be a number"):
            pipeline.accept_spec(site_name, design_id, {"pad": {"min_x_m": "x"}})
