"""The map goes out first: a revision is stored, handed to the subscribers (what the ROS link
gets) and announced before its design checks are made; the checks follow as a job of their
own, kept with the revision and announced by a ``checks`` event. The summary says
``pending`` until then; checks that fail leave the revision standing with the reason; a
server killed between the two steps makes the checks when it comes back. On SQLite and on
PostgreSQL."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import warnings

import httpx
import pytest
import sqlalchemy as sa
from checks_engines import SLEEP_ENV, FailingChecksEngine, GatedChecksEngine
from svc_helpers import HERE, NO_DATUM_CHECK_M, free_socket, wait_served
from test_checks_route import _npy, checked_summary, plane_design, plane_m

from embank.service.auth import create_token
from embank.service.http.app import create_app
from embank.service.settings import Settings
from embank.service.storage.db import Database
from tests.support.polling import wait_until

REAL_ENGINE = "embank.service.pipeline.engine:DesignPackageEngine"
BASE = "/v1/sites/plane/designs/{}/revisions"


def _admin_token(url: str) -> str:
    db = Database(url)
    db.migrate()
    _, secret = create_token(db, role="admin", sites=["*"], label="tests")
    db.dispose()
    return secret


def _rows(url: str, sql: str) -> list[tuple]:
    engine = sa.create_engine(url)
    try:
        with engine.connect() as conn:
            return [tuple(row) for row in conn.execute(sa.text(sql)).all()]
    finally:
        engine.dispose()


def _payload(value) -> dict:
    return json.loads(value) if isinstance(value, str) else value


def _serve(url: str, engine: str, **env: str) -> tuple[subprocess.Popen, str]:
    """`embank serve` on url with the named engine, a 1 s job lease and a quick poll."""
    sock = free_socket()
    port = sock.getsockname()[1]
    sock.close()
    environ = dict(
        os.environ,
        PYTHONPATH=os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")]),
        EMBANK_DESIGN_ENGINE=engine,
        EMBANK_POLL_INTERVAL_S="0.05",
        EMBANK_JOB_LEASE_S="1.0",
        EMBANK_DECODE_PROCESSES="0",
        EMBANK_EXPORT_CACHE_DIR=env.pop("export_dir"),
        **env,
    )
    proc = subprocess.Popen(
        [sys.executable, "-m", "embank", "serve", "--db", url, "--port", str(port)],
        env=environ,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    base_url = f"http://127.0.0.1:{port}"
    wait_served(proc, base_url, timeout_s=30.0)
    return proc, base_url


class _App:
    """create_app(settings, engine=engine) in this process, with the subscribers' calls."""

    def __init__(self, url: str, engine):
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", "Using `httpx` with `starlette.testclient`")
            from starlette.testclient import TestClient
        settings = Settings(
            database_url=url,
            poll_interval_s=0.05,
            token_cache_s=0.0,
            decode_processes=0,
            max_datum_offset_m=NO_DATUM_CHECK_M,
        )
        token = _admin_token(url)
        self.app = create_app(settings, engine=engine)
        self.handed: list[tuple[str, int, tuple[int, int], int]] = []
        self.app.state.ctx.pipeline.subscribe(self._handed)
        self.client = TestClient(self.app, headers={"Authorization": f"Bearer {token}"})

    def _handed(self, site, number, result, current, design_id) -> None:
        self.handed.append((site, number, result.desired.z_m.shape, design_id))


def test_the_subscriber_holds_the_map_while_the_checks_wait_then_they_follow(own_db_url):
    engine = GatedChecksEngine()
    served = _App(own_db_url, engine)
    with served.client as c:
        try:
            design_id = plane_design(c)  # answered once revision 1 is stored and handed on
            base = BASE.format(design_id)
            assert engine.began.wait(30)  # a worker runs the checks; they wait at the gate
            assert served.handed == [("plane", 1, plane_m().shape, design_id)]
            summary = c.get(f"{base}/1").json()
            assert summary["checks"]["state"] == "pending" and summary["checks"]["drains"] is None
            assert summary["volumes"]["checks"] == {"state": "pending"}
            latest = c.get(f"{base}/latest")
            pending_etag = latest.headers["etag"]
            assert pending_etag == f'"d{design_id}-r1-checks-pending"' == latest.json()["etag"]
            assert (
                c.get(f"{base}/latest", headers={"If-None-Match": pending_etag}).status_code == 304
            )
            kinds = [k for (k,) in _rows(own_db_url, "SELECT kind FROM events ORDER BY id")]
            assert "revision" in kinds and "checks" not in kinds
            assert _rows(own_db_url, "SELECT checks FROM revisions") == [(None,)]
            # the machine's map is there before the checks: the stored desired heights
            desired = c.get(f"{base}/1/desired", params={"format": "npy"})
            assert desired.status_code == 200
            # a later survey is revised and handed on while revision 1's checks still wait
            r = c.post(
                "/v1/sites/plane/surveys", content=_npy(plane_m(-0.01)), params={"format": "npy"}
            )
            assert r.status_code == 201
            assert wait_until(lambda: [h[1] for h in served.handed] == [1, 2], deadline_s=30)
            assert [c.get(f"{base}/{n}").json()["checks"]["state"] for n in (1, 2)] == [
                "pending",
                "pending",
            ]
        finally:
            engine.gate.set()
        done = checked_summary(c, base, 1)
        assert done["checks"]["state"] == "done" and done["checks"]["drains"] is True
        # a poller holding revision 2's pending ETag sees its checks land: the ETag moves on
        checked_summary(c, base, 2)
        polled = c.get(
            f"{base}/latest", headers={"If-None-Match": f'"d{design_id}-r2-checks-pending"'}
        )
        assert polled.status_code == 200 and polled.json()["checks"]["state"] == "done"
        assert polled.headers["etag"] == f'"d{design_id}-r2-checks-done"'
        assert done["checks"]["previous_drains"] is None
        assert done["checks"]["stops_draining"] is False
        report = c.get(f"{base}/1/checks").json()
        assert {k: done["checks"][k] for k in report["counts"]} == report["counts"]
        (stored, _) = _rows(own_db_url, "SELECT checks FROM revisions ORDER BY number")
        assert {k: report[k] for k in _payload(stored[0])} == _payload(stored[0])
        # revision 2's checks follow revision 1's and compare with them
        second = checked_summary(c, base, 2)["checks"]
        assert second["state"] == "done" and second["previous_drains"] is True
        events = _rows(own_db_url, "SELECT kind, payload FROM events ORDER BY id")
        kinds = [k for k, _ in events]
        assert kinds.index("revision") < kinds.index("checks") and kinds.count("checks") == 2
        checks_events = [_payload(p) for k, p in events if k == "checks"]
        assert checks_events == [
            {"site": "plane", "design_id": design_id, "number": n, "state": "done", "error": None}
            for n in (1, 2)
        ]
        # the survey's jobs are its revisions' only (the checks that follow are not listed)
        jobs = c.get(f"/v1/sites/plane/surveys/{r.json()['id']}/jobs").json()
        assert [(j["cause"], j["state"]) for j in jobs] == [("survey", "done")]


def test_checks_that_fail_leave_the_revision_standing_with_the_reason(own_db_url):
    served = _App(own_db_url, FailingChecksEngine())
    with served.client as c:
        design_id = plane_design(c)
        base = BASE.format(design_id)
        summary = checked_summary(c, base, 1)
        assert summary["checks"]["state"] == "failed"
        assert summary["checks"]["error"] == "ValueError: the soil table has no loam"
        assert summary["balanced"] is True and served.handed[0][1] == 1
        assert c.get(f"{base}/1/desired", params={"format": "npy"}).status_code == 200
        (payload,) = _rows(own_db_url, "SELECT payload FROM events WHERE kind = 'checks'")
        assert _payload(payload[0])["state"] == "failed"
        assert _payload(payload[0])["error"] == "ValueError: the soil table has no loam"
        assert _rows(own_db_url, "SELECT state FROM jobs WHERE cause = 'checks'") == [("done",)]


@pytest.mark.parametrize("backend", ["sqlite", "postgres"])
def test_a_server_killed_during_the_checks_makes_them_when_it_comes_back(
    backend, tmp_path, request
):
    url = (
        f"sqlite:///{tmp_path / 'follow.db'}"
        if backend == "sqlite"
        else request.getfixturevalue("own_pg_url")
    )
    headers = {"Authorization": f"Bearer {_admin_token(url)}"}
    export_dir = str(tmp_path / "exports")
    slow = "checks_engines:SleepingChecksEngine"
    proc, base_url = _serve(url, slow, export_dir=export_dir, **{SLEEP_ENV: "3600"})
    try:
        with httpx.Client(base_url=base_url, headers=headers, timeout=60) as c:
            design_id = plane_design(c)
            base = BASE.format(design_id)
            running = "SELECT state, attempts FROM jobs WHERE cause = 'checks'"
            assert wait_until(lambda: _rows(url, running) == [("running", 1)], deadline_s=30)
            assert c.get(f"{base}/1").json()["checks"]["state"] == "pending"
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    assert _rows(url, "SELECT checks FROM revisions") == [(None,)]
    proc, base_url = _serve(url, REAL_ENGINE, export_dir=export_dir)
    try:
        with httpx.Client(base_url=base_url, headers=headers, timeout=60) as c:
            summary = checked_summary(c, base, 1)
            assert summary["checks"]["state"] == "done" and summary["checks"]["drains"] is True
            assert _rows(url, running) == [("done", 2)]  # claimed again once its lease lapsed
            assert _rows(url, "SELECT count(*) FROM events WHERE kind = 'checks'") == [(1,)]
            (stored,) = _rows(url, "SELECT checks FROM revisions")
            assert _payload(stored[0])["counts"]["drains"] is True
            assert [v["number"] for v in c.get(base).json()] == [1]  # the revision as it was
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=30)
