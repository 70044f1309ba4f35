"""Operations: /healthz, /readyz, Prometheus /metrics, request ids in JSON logs."""

from __future__ import annotations

import json
import logging

import pytest
from svc_helpers import PAD, make_site, ramp_map, upload

from embank.service.logs import JsonFormatter


@pytest.mark.both_databases
def test_healthz_and_readyz_report_database_and_backlog(admin, server):
    assert admin.get("/healthz").json() == {"status": "ok", "checks": {}}
    ready = admin.get("/readyz")
    assert ready.status_code == 200
    checks = ready.json()["checks"]
    assert (
        checks["database"]["ok"]
        and checks["database"]["dialect"]
        == {"sqlite": "sqlite", "postgres": "postgresql"}[server.backend]
    )
    assert checks["jobs"]["ok"] and checks["jobs"]["pending"] >= 0
    assert "ros" not in checks


@pytest.mark.both_databases
def test_metrics_count_requests_revisions_and_job_lag(admin, site_name):
    make_site(admin, site_name)
    upload(admin, site_name, ramp_map())
    design = admin.post(
        f"/v1/sites/{site_name}/designs", json={"name": "d", "spec": {"pad": PAD}}
    ).json()
    upload(admin, site_name, ramp_map(offset_m=1.0))
    admin.get(
        f"/v1/sites/{site_name}/designs/{design['id']}/revisions",
        params={"after": 1, "timeout": 20},
    )
    text = admin.get("/metrics").text
    assert (
        'embank_http_requests_total{method="POST",route="/v1/sites/{site}/surveys",status="201"}'
        in text
    )
    assert "embank_http_request_duration_seconds_bucket" in text
    assert "embank_revisions_total" in text and "embank_job_lag_seconds_count" in text
    assert "embank_jobs_pending" in text and "embank_job_oldest_pending_seconds" in text


def test_request_id_is_echoed_and_logged_as_json(admin):
    r = admin.get("/healthz", headers={"X-Request-ID": "req-42"})
    assert r.headers["x-request-id"] == "req-42"
    assert len(admin.get("/healthz").headers["x-request-id"]) == 32
    record = logging.LogRecord(
        "embank.service.access", logging.INFO, __file__, 1, "request", None, None
    )
    record.request_id, record.status = "req-42", 200
    assert json.loads(JsonFormatter().format(record)) | {"ts": 0} == {
        "ts": 0,
        "level": "INFO",
        "logger": "embank.service.access",
        "msg": "request",
        "request_id": "req-42",
        "status": 200,
    }


def test_readyz_reports_an_unreachable_ros_bridge(tmp_path):
    from svc_helpers import free_socket, start_server

    sock = free_socket()
    port = sock.getsockname()[1]
    sock.close()  # nothing listens here
    server = start_server(
        f"sqlite:///{tmp_path / 'ros.db'}",
        rosbridge_url=f"ws://127.0.0.1:{port}",
        rosbridge_site="s",
    )
    try:
        with server.client() as c:
            r = c.get("/readyz")
        assert r.status_code == 503
        ros = r.json()["checks"]["ros"]
        assert ros["ok"] is False and ros["connected"] is False and ros["url"].endswith(str(port))
    finally:
        server.stop()


def test_a_server_that_owns_its_process_freezes_its_long_lived_objects(tmp_path, admin):
    """`embank serve` freezes what is alive once it has started (service.http.collector); a
    test's in-process server does not, since the test process is not its own."""
    import os
    import re
    import subprocess
    import sys

    import httpx
    from svc_helpers import free_socket, wait_served

    sock = free_socket()
    port = sock.getsockname()[1]
    sock.close()
    db = f"sqlite:///{tmp_path / 'frozen.db'}"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "embank",
            "serve",
            "--insecure-dev",
            "--db",
            db,
            "--port",
            str(port),
        ],
        # an export folder of its own; no decode workers (processes of their own, unfrozen)
        env={
            **os.environ,
            "EMBANK_EXPORT_CACHE_DIR": str(tmp_path / "exports"),
            "EMBANK_DECODE_PROCESSES": "0",
        },
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        url = f"http://127.0.0.1:{port}"
        wait_served(proc, url, timeout_s=60.0)
        served = httpx.get(f"{url}/metrics", timeout=30).text
    finally:
        proc.terminate()
        proc.wait(timeout=30)
    frozen = re.compile(r"^embank_gc_frozen_objects (\S+)$", re.M)
    # the app, FastAPI, SQLAlchemy, numpy and the design's scipy: far above 50 000 objects
    assert float(frozen.search(served).group(1)) > 50_000
    assert float(frozen.search(admin.get("/metrics").text).group(1)) == 0.0
