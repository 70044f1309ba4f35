"""Polling and subscribing: ETag/304 on latest, long-poll ?after=N&timeout, SSE per site."""

from __future__ import annotations

import json
import threading
import time

import numpy as np
import pytest
from svc_helpers import PAD, make_site, ramp_map, upload

from tests.support.polling import wait_until

pytestmark = pytest.mark.both_databases  # the events' wake-ups: LISTEN/NOTIFY or a poll


def _design(admin, site: str) -> int:
    make_site(admin, site)
    upload(admin, site, ramp_map())
    return admin.post(f"/v1/sites/{site}/designs", json={"name": "d", "spec": {"pad": PAD}}).json()[
        "id"
    ]


def test_latest_has_an_etag_and_answers_304_until_a_new_revision(admin, site_name):
    design_id = _design(admin, site_name)
    url = f"/v1/sites/{site_name}/designs/{design_id}/revisions/latest"
    first = admin.get(url)
    etag = first.headers["etag"]
    assert (
        first.status_code == 200 and etag == f'"d{design_id}-r1"' and first.json()["etag"] == etag
    )
    unchanged = admin.get(url, headers={"If-None-Match": etag})
    assert (
        unchanged.status_code == 304
        and unchanged.content == b""
        and unchanged.headers["etag"] == etag
    )
    upload(admin, site_name, ramp_map(offset_m=2.0))
    changed = lambda: admin.get(url, headers={"If-None-Match": etag})  # noqa: E731
    assert wait_until(lambda: changed().status_code != 304, deadline_s=20)
    r = changed()
    assert r.status_code == 200 and r.json()["number"] == 2 and r.headers["etag"] != etag


def test_latest_before_any_revision_is_404(admin, site_name):
    make_site(admin, site_name)
    design = admin.post(
        f"/v1/sites/{site_name}/designs", json={"name": "d", "spec": {"pad": PAD}}
    ).json()
    assert design["latest_revision"] == 0 and design["original_survey_id"] is None
    r = admin.get(f"/v1/sites/{site_name}/designs/{design['id']}/revisions/latest")
    assert r.status_code == 404 and "no revision yet" in r.json()["detail"]
    # The first survey becomes the design's original terrain and gives revision 1.
    upload(admin, site_name, ramp_map())
    r = admin.get(
        f"/v1/sites/{site_name}/designs/{design['id']}/revisions",
        params={"after": 0, "timeout": 20},
    )
    assert [v["number"] for v in r.json()] == [1]


def test_long_poll_returns_when_the_revision_arrives(admin, site_name, server):
    design_id = _design(admin, site_name)
    hub = server.app.state.ctx.hub
    result = {}

    def poll():
        with server.client(server.admin_token) as c:
            started = time.monotonic()
            r = c.get(
                f"/v1/sites/{site_name}/designs/{design_id}/revisions",
                params={"after": 1, "timeout": 30},
            )
            result["numbers"] = [v["number"] for v in r.json()]
            result["waited_s"] = time.monotonic() - started

    waiting = hub.waiting
    thread = threading.Thread(target=poll)
    thread.start()
    assert wait_until(lambda: hub.waiting > waiting, poll_s=0.01)  # the long-poll waits
    upload(admin, site_name, ramp_map(offset_m=1.0))
    thread.join(timeout=40)
    assert result["numbers"] == [2]
    assert result["waited_s"] < 30  # woken by the revision, not by the timeout


def test_long_poll_times_out_with_an_empty_list(admin, site_name):
    design_id = _design(admin, site_name)
    r = admin.get(
        f"/v1/sites/{site_name}/designs/{design_id}/revisions", params={"after": 1, "timeout": 0.3}
    )
    assert r.status_code == 200 and r.json() == []


def test_sse_streams_survey_revision_and_progress_events(admin, site_name, server):
    design_id = _design(admin, site_name)
    events = []
    opened = threading.Event()

    def listen():
        with (
            server.client(server.admin_token) as c,
            c.stream("GET", f"/v1/sites/{site_name}/events", params={"max_events": 3}) as r,
        ):
            assert r.headers["content-type"].startswith("text/event-stream")
            lines = r.iter_lines()
            assert next(lines) == "retry: 2000"
            opened.set()  # the stream starts at the site's newest event, before the upload
            block = {}
            for line in lines:
                if line.startswith(("id:", "event:", "data:")):
                    key, _, value = line.partition(":")
                    block[key] = value.strip()
                elif line == "" and "event" in block:
                    events.append(block)
                    block = {}

    thread = threading.Thread(target=listen)
    thread.start()
    assert opened.wait(timeout=20)
    upload(admin, site_name, ramp_map(offset_m=1.0))
    thread.join(timeout=30)
    assert [e["event"] for e in events] == ["survey", "revision", "progress"]
    ids = [int(e["id"]) for e in events]
    assert ids == sorted(ids)
    revision = json.loads(events[1]["data"])
    assert revision == {
        "site": site_name,
        "design_id": design_id,
        "number": 2,
        "survey_id": revision["survey_id"],
        "balanced": True,
        "cause": "survey",
        "sentence": f"revision 2 of design {design_id} from survey {revision['survey_id']} "
        "after a new survey, balanced",
    }
    progress = json.loads(events[2]["data"])
    assert progress["number"] == 2 and 0.0 <= progress["moved_share"] <= 1.0


def test_sse_resumes_after_last_event_id(admin, site_name):
    _design(admin, site_name)
    with admin.stream(
        "GET", f"/v1/sites/{site_name}/events", params={"after": 0, "max_events": 3}
    ) as r:
        lines = [line for line in r.iter_lines() if line.startswith("id:")]
    # From the start: survey, revision 1 (cause design), progress.
    assert len(lines) == 3
    second_id = lines[1].split(":")[1].strip()
    with admin.stream(
        "GET",
        f"/v1/sites/{site_name}/events",
        headers={"Last-Event-ID": second_id},
        params={"max_events": 1},
    ) as r:
        resumed = [line for line in r.iter_lines() if line.startswith("id:")]
    assert resumed == [lines[2]]


def test_a_survey_the_design_cannot_use_fails_its_job_by_name(admin, site_name):
    """A design made before any survey; the first survey leaves the pad unknown, so the site's
    state never knew the pad and the design cannot be made on it."""
    make_site(admin, site_name)
    small_pad = {"min_x_m": 0.0, "min_y_m": 0.0, "max_x_m": 2.0, "max_y_m": 2.0}
    design_id = admin.post(
        f"/v1/sites/{site_name}/designs", json={"name": "d", "spec": {"pad": small_pad}}
    ).json()["id"]
    holes = ramp_map()
    z = holes.z_m.copy()
    z[:2, :2] = np.nan  # exactly the pad's cells are unknown in this survey
    survey = upload(admin, site_name, holes.with_z(z)).json()
    url = f"/v1/sites/{site_name}/surveys/{survey['id']}/jobs"
    settled = lambda: admin.get(url).json()[0]["state"] not in ("pending", "running")  # noqa: E731
    assert wait_until(settled, deadline_s=20)
    jobs = admin.get(url).json()
    assert jobs == [
        {
            "id": survey["jobs"][0],
            "design_id": design_id,
            "survey_id": survey["id"],
            "state": "failed",
            "error": "the design cannot be recomputed: pad covers no known cell of the survey",
            "cause": "survey",
            "attempts": 1,
        }
    ]
    assert admin.get(f"/v1/sites/{site_name}/designs/{design_id}").json()["latest_revision"] == 0


def test_desired_downloads_of_an_immutable_revision_answer_304_on_their_etag(admin, site_name):
    design_id = _design(admin, site_name)
    url = f"/v1/sites/{site_name}/designs/{design_id}/revisions/1/desired"
    first = admin.get(url, params={"format": "npy"})
    assert first.status_code == 200 and first.headers["etag"] == f'"d{design_id}-r1-npy"'
    again = admin.get(
        url, params={"format": "npy"}, headers={"If-None-Match": first.headers["etag"]}
    )
    assert again.status_code == 304 and again.content == b""
    other_format = admin.get(
        url, params={"format": "json"}, headers={"If-None-Match": first.headers["etag"]}
    )
    assert other_format.status_code == 200
    missing = admin.get(url.replace("/1/", "/9/"), headers={"If-None-Match": "*"})
    assert missing.status_code == 404
