"""Crash safety: SIGKILL `embank serve` during uploads, restart it, and find every acknowledged
survey with all its revisions intact, gapless numbers, and no partial row."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx
import numpy as np
import pytest
from svc_helpers import (
    HERE,
    PAD,
    child_pids,
    free_socket,
    make_site,
    map_json,
    process_alive,
    ramp_map,
    upload,
    wait_served,
)

from embank.schemas.maps import MapPayload
from tests.support.polling import wait_until

EMBANK = [sys.executable, "-m", "embank"]


@pytest.fixture(scope="module", autouse=True)
def _export_folder(tmp_path_factory):
    """The served processes cache exports in a folder of their own: a service removes the
    partial export files of its folder as it starts."""
    with pytest.MonkeyPatch.context() as env:
        env.setenv("EMBANK_EXPORT_CACHE_DIR", str(tmp_path_factory.mktemp("exports")))
        yield


def _env(**extra: str) -> dict:
    env = dict(os.environ, **extra)
    env["PYTHONPATH"] = os.pathsep.join([str(HERE), env.get("PYTHONPATH", "")])
    env["EMBANK_DESIGN_ENGINE"] = "svc_standin_engine:StandinEngine"
    env["EMBANK_POLL_INTERVAL_S"] = "0.05"
    env["EMBANK_JOB_LEASE_S"] = "1.0"  # a killed worker's job is claimed again after 1 s
    env["EMBANK_STANDIN_KILLS"] = "1"  # svc_standin_engine.KILL_ENV
    # the poison survey's one cell of KILLER_HEIGHT_M passes the height rules with these
    env["EMBANK_HEIGHT_MARGIN_M"] = "1000"
    env["EMBANK_SPIKE_LIMIT_M"] = "1000"
    # the uploads here are small map JSON, decoded in the request thread with or without
    # decode workers (their crashes and kills: test_decode_workers.py)
    env["EMBANK_DECODE_PROCESSES"] = "0"
    return env


def _spawn(db_url: str, **extra_env: str) -> tuple[subprocess.Popen, str]:
    """embank serve without waiting for it (it may be killed by its own worker at once)."""
    sock = free_socket()
    port = sock.getsockname()[1]
    sock.close()
    proc = subprocess.Popen(
        [*EMBANK, "serve", "--db", db_url, "--port", str(port)],
        env=_env(**extra_env),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    return proc, f"http://127.0.0.1:{port}"


def _serve(db_url: str, **extra_env: str) -> tuple[subprocess.Popen, str]:
    """embank serve, once it answers."""
    proc, url = _spawn(db_url, **extra_env)
    wait_served(proc, url)
    return proc, url


def _token(db_url: str) -> str:
    out = subprocess.run(
        [*EMBANK, "token", "create", "--role", "admin", "--site", "*", "--db", db_url],
        env=_env(),
        capture_output=True,
        text=True,
        check=True,
    )
    return out.stdout.strip()


def _token_in_process(db_url: str) -> str:
    from embank.service.auth import create_token
    from embank.service.storage.db import Database

    db = Database(db_url)
    db.migrate()
    _, secret = create_token(db, role="admin", sites=["*"])
    db.dispose()
    return secret


@pytest.mark.parametrize("backend", ["sqlite", "postgres"])
def test_sigkill_during_uploads_loses_no_acknowledged_survey_or_revision(
    backend, tmp_path, request, site_name
):
    db_url = (
        f"sqlite:///{tmp_path / 'crash.db'}"
        if backend == "sqlite"
        else request.getfixturevalue("pg_url")
    )
    headers = {
        "Authorization": f"Bearer {_token(db_url) if backend == 'sqlite' else _token_in_process(db_url)}"
    }
    proc, url = _serve(db_url)
    acknowledged: list[int] = []
    stop = threading.Event()
    try:
        with httpx.Client(base_url=url, headers=headers, timeout=30) as c:
            make_site(c, site_name)
            design_id = c.post(
                f"/v1/sites/{site_name}/designs", json={"name": "d", "spec": {"pad": PAD}}
            ).json()["id"]

        def keep_uploading():
            i = 0
            with httpx.Client(base_url=url, headers=headers, timeout=30) as c:
                while not stop.is_set():
                    i += 1
                    body = map_json(ramp_map(offset_m=0.01 * i))
                    try:
                        r = c.post(
                            f"/v1/sites/{site_name}/surveys",
                            content=body,
                            headers={
                                "Content-Type": "application/json",
                                "Idempotency-Key": f"k{i}",
                            },
                        )
                    except httpx.TransportError:
                        return
                    if r.status_code == 201:
                        acknowledged.append(r.json()["id"])

        threads = [threading.Thread(target=keep_uploading) for _ in range(3)]
        for t in threads:
            t.start()
        assert wait_until(lambda: len(acknowledged) >= 10, deadline_s=60, poll_s=0.02)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
        stop.set()
        for t in threads:
            t.join(timeout=30)
    finally:
        stop.set()
        if proc.poll() is None:
            proc.kill()
    proc, url = _serve(db_url)
    try:
        with httpx.Client(base_url=url, headers=headers, timeout=30) as c:
            surveys = [
                s["id"]
                for s in c.get(f"/v1/sites/{site_name}/surveys", params={"limit": 1000}).json()
            ]
            assert set(acknowledged) <= set(surveys)
            pending = lambda: c.get("/readyz").json()["checks"]["jobs"]["pending"]  # noqa: E731
            assert wait_until(lambda: pending() == 0, deadline_s=60), pending()
            revisions = c.get(
                f"/v1/sites/{site_name}/designs/{design_id}/revisions", params={"limit": 1000}
            ).json()
            assert [r["number"] for r in revisions] == list(range(1, len(surveys) + 1))
            assert [r["survey_id"] for r in revisions] == surveys
            for (
                revision
            ) in revisions:  # each blob passes its checksum and is the level of its survey
                got = c.get(
                    f"/v1/sites/{site_name}/designs/{design_id}/revisions/{revision['number']}/desired",
                    params={"format": "json"},
                )
                desired = MapPayload.model_validate_json(got.content).to_domain()
                assert np.allclose(desired.z_m, revision["free_value"], atol=1e-4)
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=20)


def _job_when_settled(proc: subprocess.Popen, url: str, headers: dict, path: str) -> dict | None:
    """The job once it is failed or done, or None when the process died first."""
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            return None
        try:
            job = httpx.get(url + path, headers=headers, timeout=2).json()[0]
        except (httpx.TransportError, ValueError, KeyError):
            time.sleep(0.1)
            continue
        if job["state"] in ("done", "failed"):
            return job
        time.sleep(0.1)
    raise AssertionError("the job neither settled nor killed its process within 60 s")


def _settle_through_kills(proc, url: str, headers: dict, jobs_path: str, db_url: str):
    """(job, deaths, proc, url): restart the server each time the job kills it, until it settles."""
    deaths = 0
    while (job := _job_when_settled(proc, url, headers, jobs_path)) is None:
        assert proc.wait(timeout=10) == -signal.SIGKILL
        deaths += 1
        assert deaths <= 3, "the job was claimed more often than max_job_attempts"
        proc, url = _spawn(db_url)
    return job, deaths, proc, url


@pytest.mark.parametrize("backend", ["sqlite", "postgres"])
def test_a_revision_that_always_kills_its_worker_fails_after_three_attempts(
    backend, tmp_path, request, site_name
):
    """The stand-in engine SIGKILLs its process on a survey holding 666 m. Each claim commits
    its attempt before the compute, so the job ends failed (with a job_failed event) on the
    fourth start instead of crash-looping, and later surveys revise as before."""
    from svc_standin_engine import KILLER_HEIGHT_M

    db_url = (  # its own database: another test's server must not compute the poison
        f"sqlite:///{tmp_path / 'kill.db'}"
        if backend == "sqlite"
        else request.getfixturevalue("own_pg_url")
    )
    headers = {"Authorization": f"Bearer {_token_in_process(db_url)}"}
    proc, url = _serve(db_url)
    try:
        with httpx.Client(base_url=url, headers=headers, timeout=30) as c:
            make_site(c, site_name)
            assert upload(c, site_name, ramp_map()).is_success
            design_id = c.post(
                f"/v1/sites/{site_name}/designs", json={"name": "d", "spec": {"pad": PAD}}
            ).json()["id"]
            poison = ramp_map().z_m.copy()
            poison[0, 0] = KILLER_HEIGHT_M
            r = upload(c, site_name, ramp_map().with_z(poison))
            assert r.status_code == 201, r.text
        jobs_path = f"/v1/sites/{site_name}/surveys/{r.json()['id']}/jobs"
        job, deaths, proc, url = _settle_through_kills(proc, url, headers, jobs_path, db_url)
        assert deaths == 3
        assert job["state"] == "failed" and job["attempts"] == 3
        assert "stopped its worker 3 times" in job["error"]
        with httpx.Client(base_url=url, headers=headers, timeout=30) as c:
            with c.stream(
                "GET", f"/v1/sites/{site_name}/events", params={"after": 0, "max_events": 5}
            ) as stream:
                kinds = [line[7:] for line in stream.iter_lines() if line.startswith("event:")]
            assert kinds == ["survey", "revision", "progress", "survey", "job_failed"]
            r = upload(c, site_name, ramp_map(offset_m=0.5))
            assert r.status_code == 201
            revisions = c.get(
                f"/v1/sites/{site_name}/designs/{design_id}/revisions",
                params={"after": 1, "timeout": 30},
            ).json()
            assert [rev["number"] for rev in revisions] == [2]
            assert revisions[0]["survey_id"] == r.json()["id"]
            assert revisions[0]["free_value"] == pytest.approx(3.0, abs=1e-5)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            proc.wait(timeout=20)


@pytest.mark.parametrize("backend", ["sqlite", "postgres"])
def test_a_design_whose_revision_1_always_kills_its_worker_ends_failed(
    backend, tmp_path, request, site_name
):
    """Revision 1 of a new design kills the process in the request itself, then its worker
    twice more: the job ends failed after 3 attempts, the design with it (state "failed", in a
    job_failed event), it gets no job from later surveys and cannot be re-activated."""
    from svc_standin_engine import KILLER_HEIGHT_M

    db_url = (
        f"sqlite:///{tmp_path / 'kill1.db'}"
        if backend == "sqlite"
        else request.getfixturevalue("own_pg_url")
    )
    headers = {"Authorization": f"Bearer {_token_in_process(db_url)}"}
    proc, url = _serve(db_url)
    poison = ramp_map().z_m.copy()
    poison[0, 0] = KILLER_HEIGHT_M
    try:
        with httpx.Client(base_url=url, headers=headers, timeout=30) as c:
            make_site(c, site_name)
            r = upload(c, site_name, ramp_map().with_z(poison))
            assert r.status_code == 201, r.text
            with pytest.raises(httpx.TransportError):
                c.post(f"/v1/sites/{site_name}/designs", json={"name": "d", "spec": {"pad": PAD}})
        assert proc.wait(timeout=10) == -signal.SIGKILL
        jobs_path = f"/v1/sites/{site_name}/surveys/{r.json()['id']}/jobs"
        proc, url = _spawn(db_url)
        job, deaths, proc, url = _settle_through_kills(proc, url, headers, jobs_path, db_url)
        assert 1 + deaths == 3  # the request's own compute was the first
        assert (job["state"], job["attempts"], job["cause"]) == ("failed", 3, "design")
        with httpx.Client(base_url=url, headers=headers, timeout=30) as c:
            designs = c.get(f"/v1/sites/{site_name}/designs").json()
            assert [(d["name"], d["state"], d["latest_revision"]) for d in designs] == [
                ("d", "failed", 0)
            ]
            design_id = designs[0]["id"]
            failed = c.get(f"/v1/sites/{site_name}/designs", params={"state": "failed"}).json()
            assert [d["id"] for d in failed] == [design_id]
            with c.stream(
                "GET", f"/v1/sites/{site_name}/events", params={"after": 0, "max_events": 2}
            ) as stream:
                lines = [line for line in stream.iter_lines() if line.startswith("data:")]
            payloads = [json.loads(line[5:]) for line in lines]
            assert payloads[1]["design_id"] == design_id
            assert payloads[1]["design_state"] == "failed"
            assert "stopped its worker 3 times" in payloads[1]["error"]
            later = upload(c, site_name, ramp_map(offset_m=0.5))
            assert later.status_code == 201, later.text
            assert later.json()["jobs"] == []
            assert c.get(f"/v1/sites/{site_name}/surveys/{later.json()['id']}/jobs").json() == []
            again = c.patch(f"/v1/sites/{site_name}/designs/{design_id}", json={"state": "active"})
            assert again.status_code == 409, again.text
            assert "failed" in again.json()["detail"]
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            proc.wait(timeout=20)


def test_serve_refuses_to_start_without_an_admin_token(tmp_path):
    db_url = f"sqlite:///{tmp_path / 'empty.db'}"
    out = subprocess.run(
        [*EMBANK, "serve", "--db", db_url, "--port", "1"],
        env=_env(),
        capture_output=True,
        text=True,
    )
    assert out.returncode == 2
    assert "no admin token" in out.stderr and "--insecure-dev" in out.stderr


def test_token_create_refuses_a_bad_database_url(tmp_path):
    out = subprocess.run(
        [*EMBANK, "token", "create", "--role", "viewer", "--site", "a", "--db", "nosuchdb://x"],
        env=_env(),
        capture_output=True,
        text=True,
    )
    assert out.returncode == 2 and "cannot open the database" in out.stderr
    assert not list(Path(tmp_path).iterdir())


def test_two_serve_processes_on_one_postgres_share_jobs_and_events(request, site_name):
    db_url = request.getfixturevalue("pg_url")
    headers = {"Authorization": f"Bearer {_token_in_process(db_url)}"}
    (proc_a, url_a), (proc_b, url_b) = _spawn(db_url), _spawn(db_url)  # they start together
    try:
        for proc, url in ((proc_a, url_a), (proc_b, url_b)):
            wait_served(proc, url)
        with (
            httpx.Client(base_url=url_a, headers=headers, timeout=30) as a,
            httpx.Client(base_url=url_b, headers=headers, timeout=30) as b,
        ):
            make_site(a, site_name)
            design_id = b.post(
                f"/v1/sites/{site_name}/designs", json={"name": "d", "spec": {"pad": PAD}}
            ).json()["id"]
            for i in range(6):  # uploads alternate between the processes
                client = (a, b)[i % 2]
                r = upload(client, site_name, ramp_map(offset_m=float(i)))
                assert r.status_code == 201
            numbers = []
            deadline = time.monotonic() + 30
            while len(numbers) < 6 and time.monotonic() < deadline:
                got = b.get(
                    f"/v1/sites/{site_name}/designs/{design_id}/revisions",
                    params={"after": len(numbers), "timeout": 10},
                ).json()
                numbers += [r["number"] for r in got]
            assert numbers == [1, 2, 3, 4, 5, 6]
            with a.stream(
                "GET", f"/v1/sites/{site_name}/events", params={"after": 0, "max_events": 18}
            ) as r:
                kinds = [
                    line.split(":", 1)[1].strip()
                    for line in r.iter_lines()
                    if line.startswith("event:")
                ]
            assert (
                kinds.count("survey") == 6
                and kinds.count("revision") == 6
                and kinds.count("progress") == 6
            )
    finally:
        for proc in (proc_a, proc_b):
            proc.send_signal(signal.SIGTERM)
        for proc in (proc_a, proc_b):
            proc.wait(timeout=20)


def test_sigterm_ends_open_event_streams_and_long_polls_and_exits_0(tmp_path, site_name):
    """SIGTERM with an SSE stream and a long-poll open: both get a complete response (the
    stream ends, it is not cut by uvicorn's graceful-shutdown timeout) and the process exits
    0. The 10 s bound is a correctness bound (without the fix the stream never ends)."""
    db_url = f"sqlite:///{tmp_path / 'term.db'}"
    headers = {"Authorization": f"Bearer {_token_in_process(db_url)}"}
    proc, url = _serve(db_url)
    outcome: dict[str, object] = {}
    opened = threading.Barrier(3)
    try:
        with httpx.Client(base_url=url, headers=headers, timeout=30) as c:
            make_site(c, site_name)
            design_id = c.post(
                f"/v1/sites/{site_name}/designs", json={"name": "d", "spec": {"pad": PAD}}
            ).json()["id"]

        def listen():
            try:
                with httpx.stream(
                    "GET", f"{url}/v1/sites/{site_name}/events", headers=headers, timeout=60
                ) as r:
                    lines = r.iter_lines()
                    assert next(lines) == "retry: 2000"
                    opened.wait()
                    outcome["sse"] = [r.status_code, *lines]
            except httpx.HTTPError as exc:
                outcome["sse"] = exc

        def long_poll():
            opened.wait()
            try:
                r = httpx.get(
                    f"{url}/v1/sites/{site_name}/designs/{design_id}/revisions",
                    params={"after": 0, "timeout": 30},
                    headers=headers,
                    timeout=60,
                )
                outcome["poll"] = (r.status_code, r.json())
            except httpx.HTTPError as exc:
                outcome["poll"] = exc

        threads = [threading.Thread(target=f, daemon=True) for f in (listen, long_poll)]
        for t in threads:
            t.start()
        opened.wait(timeout=10)
        time.sleep(0.3)  # the long-poll request is in the server
        proc.send_signal(signal.SIGTERM)
        wait_until(lambda: proc.poll() is not None, deadline_s=10)
        assert proc.poll() == 0
        for t in threads:
            t.join(timeout=5)
        assert outcome["sse"] == [200, ""]  # a clean end after the retry line's blank line
        assert outcome["poll"] == (200, [])  # answered like a timeout
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


@pytest.mark.parametrize("backend", ["sqlite", "postgres"])
def test_sigterm_during_a_compute_in_a_child_exits_at_once_and_gives_the_job_back(
    backend, tmp_path, request, site_name
):
    """With 2 workers the computes run in child processes (service.compute.processes). SIGTERM
    while one computes (a 30 s stand-in compute) ends the server with 0 within its grace
    period, no child outlives it, and the job is pending again with its attempt not counted."""
    from sqlalchemy import create_engine, text

    db_url = (
        f"sqlite:///{tmp_path / 'term.db'}"
        if backend == "sqlite"
        else request.getfixturevalue("own_pg_url")
    )
    headers = {"Authorization": f"Bearer {_token_in_process(db_url)}"}
    proc, url = _serve(db_url, EMBANK_WORKERS="2")
    computing = tmp_path / "computing"
    spec = {"pad": PAD, "sleep_s": 30.0, "started_file": str(computing)}
    try:
        with httpx.Client(base_url=url, headers=headers, timeout=30) as c:
            make_site(c, site_name)
            design = c.post(f"/v1/sites/{site_name}/designs", json={"name": "slow", "spec": spec})
            assert design.status_code == 201, design.text  # no survey yet: nothing computed
            r = upload(c, site_name, ramp_map())
            assert r.status_code == 201, r.text
            jobs_path = f"/v1/sites/{site_name}/surveys/{r.json()['id']}/jobs"
            running = lambda: c.get(jobs_path).json()[0]["state"] == "running"  # noqa: E731
            assert wait_until(running, deadline_s=30), "the job was never claimed"
        assert wait_until(computing.exists, deadline_s=30)  # the child is inside the compute
        children = child_pids(proc.pid)
        assert len(children) >= 2  # the two compute processes
        started = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=15) == 0
        assert time.monotonic() - started < 8.0  # not the 30 s of the compute
        outlived = lambda: [pid for pid in children if process_alive(pid)]  # noqa: E731
        assert wait_until(lambda: not outlived(), deadline_s=5), "a compute outlived its server"
        engine = create_engine(db_url)
        with engine.connect() as conn:
            job = conn.execute(text("SELECT state, attempts, lease_owner FROM jobs")).one()
        engine.dispose()
        assert tuple(job) == ("pending", 0, None)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=20)
