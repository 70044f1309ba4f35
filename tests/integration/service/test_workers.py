"""Job workers: WORKERS = N revise distinct designs at once, and an upload to another site
never waits for a revision being computed (the compute holds no write transaction)."""

from __future__ import annotations

import os
import time

import httpx
import pytest
import svc_standin_engine as standin
from svc_helpers import PAD, make_site, ramp_map, start_server, upload

from tests.support.polling import wait_until


@pytest.fixture()
def url(request, tmp_path):
    """A database of this test alone: no other test's server may claim its jobs. SQLite, or
    PostgreSQL where a test is parametrised with it (jobs claimed at once, row locks)."""
    if getattr(request, "param", "sqlite") == "sqlite":
        return f"sqlite:///{tmp_path / 'workers.db'}"
    return request.getfixturevalue("own_pg_url")


def _client(server) -> httpx.Client:
    return server.client(server.admin_token)


def _designs(c: httpx.Client, names: list[str], spec: dict) -> list[int]:
    ids = []
    for name in names:
        make_site(c, name)
        assert upload(c, name, ramp_map()).status_code == 201
        r = c.post(f"/v1/sites/{name}/designs", json={"name": "d", "spec": spec})
        assert r.status_code == 201, r.text
        ids.append(r.json()["id"])
    return ids


def _settled(c: httpx.Client, site: str, survey_id: int) -> dict:
    job = lambda: c.get(f"/v1/sites/{site}/surveys/{survey_id}/jobs").json()[0]  # noqa: E731
    assert wait_until(lambda: job()["state"] not in ("pending", "running"), deadline_s=30), job()
    return job()


@pytest.mark.parametrize(
    ("url", "workers"), [("sqlite", 1), ("sqlite", 2), ("postgres", 2)], indirect=["url"]
)
def test_two_workers_compute_two_designs_at_once_and_one_cannot(url, workers, site_name):
    """Each compute waits for a second one to meet it: only two workers can. Threads (the
    stand-in's barrier is of this process), as with compute_processes=0."""
    server = start_server(url, workers=workers, compute_processes=0)
    sites = [f"{site_name}-a", f"{site_name}-b"]
    try:
        with _client(server) as c:
            # the computes of one worker never meet: a short wait shows that as well as a long
            meet_s = standin.WAIT_S if workers == 2 else 1.0
            _designs(c, sites, {"pad": PAD, "meet": True, "meet_s": meet_s})
            surveys = [upload(c, s, ramp_map(offset_m=0.5)).json()["id"] for s in sites]
            jobs = [_settled(c, s, n) for s, n in zip(sites, surveys, strict=True)]
    finally:
        server.stop()
        standin.MEETING.reset()
    if workers == 2:
        assert [j["state"] for j in jobs] == ["done", "done"]
    else:
        assert [j["state"] for j in jobs] == ["failed", "failed"]
        assert all("no second compute met this one" in j["error"] for j in jobs)


def test_two_workers_compute_in_two_child_processes_at_once(url, site_name, tmp_path):
    """WORKERS = 2 computes in two child processes (service.compute.processes, the default
    for workers > 1): each compute waits for one of ANOTHER process to meet it."""
    server = start_server(url, workers=2)
    sites = [f"{site_name}-a", f"{site_name}-b"]
    try:
        with _client(server) as c:
            _designs(c, sites, {"pad": PAD, "meet_dir": str(tmp_path)})
            surveys = [upload(c, s, ramp_map(offset_m=0.5)).json()["id"] for s in sites]
            jobs = [_settled(c, s, n) for s, n in zip(sites, surveys, strict=True)]
    finally:
        server.stop()
    assert [j["state"] for j in jobs] == ["done", "done"], jobs
    pids = {int(p.stem) for p in tmp_path.glob("*.pid")}
    assert len(pids) == 2 and os.getpid() not in pids


@pytest.mark.parametrize("compute_processes", [None, 0])
def test_with_compute_children_one_thread_more_takes_the_next_job(
    tmp_path, site_name, compute_processes
):
    """WORKERS = 2 computing in two children runs three job threads: a third job is claimed
    (running) while two compute 1.5 s, and reads its maps and waits for a child meanwhile.
    Two threads computing in-process (compute_processes = 0) hold two jobs at a time: all
    three read as running only for the instant between one job's end and the next claim.
    SQLite alone: the threads do not depend on the database."""
    url = f"sqlite:///{tmp_path / 'threads.db'}"
    server = start_server(url, workers=2, compute_processes=compute_processes)
    sites = [f"{site_name}-{k}" for k in "abc"]
    all_running_since, longest_s = None, 0.0
    try:
        with _client(server) as c:
            for site in sites:  # no survey yet: the survey's job computes revision 1
                make_site(c, site)
                r = c.post(
                    f"/v1/sites/{site}/designs",
                    json={"name": "d", "spec": {"pad": PAD, "sleep_s": 1.5}},
                )
                assert r.status_code == 201 and r.json()["latest_revision"] == 0, r.text
            surveys = [upload(c, s, ramp_map(offset_m=0.5)).json()["id"] for s in sites]
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline:
                states = [
                    c.get(f"/v1/sites/{s}/surveys/{n}/jobs").json()[0]["state"]
                    for s, n in zip(sites, surveys, strict=True)
                ]
                now = time.monotonic()
                if states == ["running"] * 3:
                    all_running_since = all_running_since or now
                    longest_s = max(longest_s, now - all_running_since)
                else:
                    all_running_since = None
                if states == ["done"] * 3:
                    break
                time.sleep(0.02)
    finally:
        server.stop()
    assert states == ["done"] * 3, states
    if compute_processes is None:
        assert longest_s > 0.5
    else:
        assert longest_s < 0.5


@pytest.mark.parametrize("url", ["sqlite", "postgres"], indirect=True)
def test_an_upload_to_another_site_does_not_wait_for_a_revision(url, site_name):
    server = start_server(url, workers=1)
    held, other = f"{site_name}-held", f"{site_name}-other"
    standin.HOLD.clear()
    try:
        with _client(server) as c:
            (design_id,) = _designs(c, [held], {"pad": PAD, "hold": True})
            make_site(c, other)
            survey = upload(c, held, ramp_map(offset_m=0.5)).json()
            jobs_url = f"/v1/sites/{held}/surveys/{survey['id']}/jobs"
            running = lambda: c.get(jobs_url).json()[0]["state"] == "running"  # noqa: E731
            assert wait_until(running, deadline_s=20, poll_s=0.02)
            r = upload(c, other, ramp_map())  # the held compute is still running
            assert r.status_code == 201, r.text
            assert c.get(jobs_url).json()[0]["state"] == "running"
            standin.HOLD.set()
            revisions = c.get(
                f"/v1/sites/{held}/designs/{design_id}/revisions",
                params={"after": 1, "timeout": 20},
            ).json()
            assert [rev["number"] for rev in revisions] == [2]
    finally:
        standin.HOLD.set()
        server.stop()
