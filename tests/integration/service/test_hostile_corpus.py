"""The hostile corpus (issue 16) against a real `embank serve` under RLIMIT_AS, on both databases.

The process runs the real design engine with a memory limit (HOSTILE_AS_BYTES, the smallest
at which the normal flows passed, measured: docs/service.md "Limits"). Normal flows run
first; then every hostile case must get its exact 4xx within its time limit while a thread
polls /healthz; then the normal flows again, and the resident memory must be back within 20 %
of what it was before the corpus. Per case the peak RSS (VmHWM, reset through
/proc/<pid>/clear_refs) and the time are printed (pytest -s).
"""

from __future__ import annotations

import json
import signal
import socket
import time
from pathlib import Path

import httpx
import numpy as np
import pytest
from hostile_files import (
    cloud,
    deep_json,
    las_bytes,
    las_offset_past_end,
    las_scale_zero,
    las_truncated,
    las_vlr_bomb,
    laz_claiming_points,
    laz_identical_points,
    long_line_spec,
    npy,
    npy_header_claiming,
    ply_vertex_lie,
    ply_with_comment,
    tif_bands,
    tif_sparse,
)
from hostile_server import (
    BODY_TIMEOUT_S,
    HOSTILE_AS_BYTES,
    HealthPoller,
    client_of,
    raw_request,
    serve_hostile,
)

from embank.design.synthetic import sloping_site
from tests.support.polling import wait_until

EXAMPLE = Path(__file__).resolve().parents[3] / "examples" / "s-curve.json"
SITE = "hostile"


@pytest.fixture(params=["sqlite", "postgres"])
def served(request, tmp_path):
    yield from serve_hostile(request, tmp_path)


def _ground():
    return sloping_site(resolution_m=0.1)  # 300 x 360 cells, the review's siteA


def _normal_flows(c: httpx.Client, ground, tmp: Path, design_id: int | None) -> int:
    """Survey (NPY, then LAZ), the S-curve design and its exports: all must work."""
    frame = ground.frame
    if design_id is None:
        site = {
            "name": SITE,
            "frame": {
                "origin_x_m": 0.0,
                "origin_y_m": 0.0,
                "resolution_m": frame.resolution_m,
                "rows": frame.rows,
                "cols": frame.cols,
            },
        }
        assert c.post("/v1/sites", json=site).status_code == 201
        r = c.post(f"/v1/sites/{SITE}/surveys", content=npy(ground.z_m), params={"format": "npy"})
        assert r.status_code == 201, r.text
        spec = json.loads(EXAMPLE.read_text())
        r = c.post(f"/v1/sites/{SITE}/designs", json={"name": "S-curve", "spec": spec})
        assert r.status_code == 201, r.text
        design_id = r.json()["id"]
    before = c.get(f"/v1/sites/{SITE}/designs/{design_id}/revisions/latest").json()["number"]
    points = cloud(300_000, x0=0.0, y0=0.0)
    points[:, 0] *= 2.0  # over the whole 30 x 36 m site
    points[:, 1] *= 36.0 / 14.0
    res = frame.resolution_m
    row = np.minimum((points[:, 1] / res).astype(int), frame.rows - 1)
    col = np.minimum((points[:, 0] / res).astype(int), frame.cols - 1)
    points[:, 2] = ground.z_m[row, col] - 0.005
    r = c.post(
        f"/v1/sites/{SITE}/surveys",
        content=las_bytes(tmp, points, suffix=".laz", point_format=6),
        params={"format": "laz"},
    )
    assert r.status_code == 201, r.text
    survey_id = r.json()["id"]
    design = f"/v1/sites/{SITE}/designs/{design_id}"
    latest = lambda: c.get(f"{design}/revisions/latest").json()  # noqa: E731
    if not wait_until(lambda: latest()["number"] > before, deadline_s=60):
        jobs = c.get(f"/v1/sites/{SITE}/surveys/{survey_id}/jobs").json()
        raise AssertionError(f"the LAZ survey made no revision: jobs {jobs}")
    number = latest()["number"]
    _wait_for_jobs(c, survey_id)  # the RSS is read with no revision half-way
    for fmt in ("tif", "landxml", "landxml"):  # the second LandXML comes from the cache
        r = c.get(f"/v1/sites/{SITE}/designs/{design_id}/revisions/{number}/desired?format={fmt}")
        assert r.status_code == 200 and len(r.content) > 1000, (fmt, r.text[:200])
    assert c.get(f"/v1/sites/{SITE}/designs").status_code == 200
    return design_id


def _wait_for_jobs(c: httpx.Client, survey_id: int) -> None:
    jobs = lambda: c.get(f"/v1/sites/{SITE}/surveys/{survey_id}/jobs").json()  # noqa: E731
    ended = lambda: all(job["state"] in ("done", "failed") for job in jobs())  # noqa: E731
    assert wait_until(ended, deadline_s=60), f"the jobs of survey {survey_id} did not end: {jobs()}"


def _upload(fmt: str, data: bytes, **params):
    return lambda c: c.post(
        f"/v1/sites/{SITE}/surveys", content=data, params={"format": fmt, **params}
    )


def _json_post(path: str, body: bytes):
    return lambda c: c.post(path, content=body, headers={"Content-Type": "application/json"})


def _cases(tmp: Path, ground, spec: dict) -> list[tuple]:
    """(name, request, status, phrase of the detail, time limit in s)."""
    z = ground.z_m
    designs = f"/v1/sites/{SITE}/designs"
    smoothing = json.loads(json.dumps(spec))
    smoothing["extent"]["terrain_smoothing_m"] = 1e6
    surrogate = b'{"name": "x", "spec": {"pad": 1, "name": "\\ud800"}}'
    return [
        ("las 375 B, 0xFFFFFFFF VLRs", _upload("las", las_vlr_bomb(tmp)), 422,
         "claims 4,294,967,295 VLRs", 5),
        ("las scale 0", _upload("las", las_scale_zero(tmp)), 422, "has a x scale of 0.0", 5),
        ("las truncated", _upload("las", las_truncated(tmp)), 422, "is truncated", 5),
        ("las point offset past the end", _upload("las", las_offset_past_end(tmp)), 422,
         "its point data should start at byte 2,000,000,000", 5),
        ("laz header claims 60 M points", _upload("laz", laz_claiming_points(tmp, 60_000_000)),
         422, "claims 60,000,000 points, over the limit of 1,000,000 points", 5),
        ("laz 1.2 M identical points", _upload("laz", laz_identical_points(tmp, 1_200_000)), 422,
         "claims 1,200,000 points, over the limit of 1,000,000 points", 5),
        ("tif sparse 30000 x 30000", _upload("tif", tif_sparse(tmp, 30_000)), 422,
         "claims 30,000 x 30,000 = 900,000,000 cells, over the limit", 5),
        ("tif sparse 100000 x 100000", _upload("tif", tif_sparse(tmp, 100_000)), 422,
         "claims 100,000 x 100,000 = 10,000,000,000 cells", 5),
        ("tif 3 bands", _upload("tif", tif_bands(tmp, count=3)), 422,
         "has 3 bands; an elevation GeoTIFF has exactly one", 5),
        ("tif complex64", _upload("tif", tif_bands(tmp, dtype="complex64")), 422,
         "holds complex values (complex64)", 5),
        ("npy header claims 100000 x 100000 f8", _upload("npy", npy_header_claiming((100_000, 100_000))),
         422, "claims 100,000 x 100,000 = 10,000,000,000 cells", 5),
        ("npy complex128", _upload("npy", npy(z.astype(np.complex128))), 422,
         "holds complex numbers (complex128)", 5),
        ("npy all +Inf", _upload("npy", npy(np.full(z.shape, np.inf, np.float32))), 422,
         "holds no finite height: 108,000 of 108,000 values are +-Inf", 5),
        ("npy truncated", _upload("npy", npy(z)[:-1000]), 422, "is truncated", 5),
        ("ply 20 MB header comment", _upload("ply", ply_with_comment(20_000_000)), 422,
         "has no end_header in its first 1,048,576 bytes", 10),
        ("ply claims 4e9 vertices", _upload("ply", ply_vertex_lie()), 422,
         "claims 4,000,000,000 points", 5),
        ("taken_at 9999-12-31T23:59:59-14:00",
         _upload("npy", npy(z), taken_at="9999-12-31T23:59:59-14:00"), 422,
         "taken_at 9999-12-31T23:59:59-14:00 is outside 1970-01-01 .. 2200-01-01", 5),
        ("Content-Encoding gzip",
         lambda c: c.post(f"/v1/sites/{SITE}/surveys?format=npy", content=b"\x1f\x8b" + b"0" * 64,
                          headers={"Content-Encoding": "gzip"}), 415,
         "Content-Encoding 'gzip' is not supported", 5),
        ("JSON nested 100000 deep", _json_post(designs, deep_json(100_000)), 422,
         "the JSON nests too deeply", 5),
        ("JSON nested 100 deep", _json_post(designs, deep_json(100)), 422,
         "nests deeper than 64 levels", 5),
        ("lone surrogate in the spec", _json_post(designs, surrogate), 422,
         "spec.name contains a lone surrogate", 5),
        ("NUL in a site description", lambda c: c.post("/v1/sites", json={
            "name": "nul-site", "frame": {"origin_x_m": 0, "origin_y_m": 0, "resolution_m": 1,
                                          "rows": 2, "cols": 2}, "description": "a\x00b"}),
         422, "description contains a NUL character", 5),
        ("terrain_smoothing_m 1e6", lambda c: c.post(designs, json={"name": "s", "spec": smoothing}),
         422, "extent.terrain_smoothing_m must be in [0, 50] m, got 1000000.0", 5),
        ("design line of 20 k vertices", _json_post(designs, long_line_spec(spec, 20_000)), 422,
         "design_line has 20,000 vertices, over the limit of 10,000", 5),
        ("design line of 1 M vertices (25 MB)", _json_post(designs, long_line_spec(spec, 1_000_000)),
         413, "exceeds the limit of 4,194,304 bytes for a JSON document (max_json_bytes)", 5),
        ("declared body of 1 GB", lambda c: raw_request(c, f"POST /v1/sites/{SITE}/surveys?format=npy "
                                                 "HTTP/1.1\r\nContent-Length: 1000000000\r\n"),
         413, "exceeds the limit of 67,108,864 bytes", 5),
    ]  # fmt: skip


def _run_case(served, c, name, send, status, phrase, limit_s, figures) -> None:
    served.reset_peak()
    rss_before = served.rss_mib()
    start = time.monotonic()
    try:
        r = send(c)
    except httpx.RemoteProtocolError:  # a 413 before the body is read may close early
        raise AssertionError(f"{name}: the connection broke") from None
    elapsed = time.monotonic() - start
    peak = served.peak_mib()
    figures.append(
        (name, r.status_code, elapsed, peak, peak - rss_before, served.worker_peak_mib())
    )
    assert r.status_code == status, (name, r.text[:300])
    assert r.headers["content-type"] == "application/problem+json", name
    detail = r.json()["detail"]
    assert phrase in detail, (name, detail)
    assert "/tmp" not in detail and "/work" not in detail, (name, detail)
    assert elapsed < limit_s, (name, elapsed)


def _stalled_uploads(served, n: int) -> list[tuple[bytes, float]]:
    """n uploads that send 3 bytes of a declared 1000 and stall: (reply head, seconds)."""
    socks = []
    for _ in range(n):
        s = socket.create_connection(("127.0.0.1", served.port), timeout=BODY_TIMEOUT_S + 8)
        s.sendall(
            (
                f"POST /v1/sites/{SITE}/surveys?format=npy HTTP/1.1\r\nHost: x\r\n"
                f"Authorization: Bearer {served.token}\r\nContent-Length: 1000\r\n\r\nabc"
            ).encode()
        )
        socks.append((s, time.monotonic()))
    replies = []
    for s, started in socks:
        data = b""
        try:
            while chunk := s.recv(4096):
                data += chunk
        except TimeoutError:
            pass
        replies.append((data.split(b"\r\n", 1)[0], time.monotonic() - started))
        s.close()
    return replies


def test_hostile_corpus_gets_4xx_in_bounded_time_and_memory(served, tmp_path):
    ground = _ground()
    spec = json.loads(EXAMPLE.read_text())
    figures: list[tuple] = []
    with client_of(served) as c:
        design_id = _normal_flows(c, ground, tmp_path, None)
        _normal_flows(c, ground, tmp_path, design_id)  # warm: imports, caches, arenas
        rss_before = served.rss_mib()
        designs_before = c.get(f"/v1/sites/{SITE}/designs").json()
        poller = HealthPoller(served.url)
        poller.start()
        for name, send, status, phrase, limit_s in _cases(tmp_path, ground, spec):
            _run_case(served, c, name, send, status, phrase, limit_s, figures)
        # An Idempotency-Key replayed with another taken_at is refused, not replayed.
        key = {"Idempotency-Key": "hostile-1"}
        first = c.post(
            f"/v1/sites/{SITE}/surveys",
            content=npy(ground.z_m),
            params={"format": "npy", "taken_at": "2026-01-01T00:00:00Z"},
            headers=key,
        )
        assert first.status_code == 201, first.text
        again = c.post(
            f"/v1/sites/{SITE}/surveys",
            content=npy(ground.z_m),
            params={"format": "npy", "taken_at": "2026-01-02T00:00:00Z"},
            headers=key,
        )
        assert again.status_code == 422 and "different upload" in again.json()["detail"]
        # A viewer asking for a mesh over its export limit; a scoped admin minting '*'.
        viewer = c.post("/v1/tokens", json={"role": "viewer", "sites": [SITE]}).json()["token"]
        scoped = c.post("/v1/tokens", json={"role": "admin", "sites": [SITE]}).json()["token"]
        number = c.get(f"/v1/sites/{SITE}/designs/{design_id}/revisions/latest").json()["number"]
        with client_of(served, viewer) as v:
            _run_case(
                served, v, "viewer LandXML of 108,000 cells",
                lambda v: v.get(f"/v1/sites/{SITE}/designs/{design_id}/revisions/{number}/desired",
                                params={"format": "landxml"}),
                413, "over the limit of 50,000 cells for role 'viewer' (export_max_cells)", 5,
                figures,
            )  # fmt: skip
        with client_of(served, scoped) as a:
            _run_case(
                served, a, "scoped admin mints a '*' admin",
                lambda a: a.post("/v1/tokens", json={"role": "admin", "sites": ["*"]}),
                403, "manages only tokens within those sites", 5, figures,
            )  # fmt: skip
        start = time.monotonic()
        stalled = _stalled_uploads(served, 50)
        figures.append(("50 stalled uploads", 408, time.monotonic() - start, 0.0, 0.0, 0.0))
        assert {head for head, _ in stalled} == {b"HTTP/1.1 408 Request Timeout"}, served.errors()
        assert max(seconds for _, seconds in stalled) < BODY_TIMEOUT_S + 5
        poller.stop_event.set()
        poller.join(5)
        # Nothing of the refused requests was stored; the design list still answers.
        designs_after = c.get(f"/v1/sites/{SITE}/designs")
        assert designs_after.status_code == 200
        assert [d["id"] for d in designs_after.json()] == [d["id"] for d in designs_before]
        assert c.get("/v1/sites/nul-site").status_code == 404
        _normal_flows(c, ground, tmp_path, design_id)
        rss_after = served.rss_mib()
    _print_figures(served, figures, rss_before, rss_after, poller)
    assert poller.failures == [] and poller.answers > 10
    assert poller.slowest_s < 3.0
    assert rss_after <= 1.2 * rss_before, (rss_before, rss_after)
    assert list((tmp_path / "exports").glob("*.part")) == []
    # SIGTERM ends the service within its grace period, even with an upload stalled.
    s = socket.create_connection(("127.0.0.1", served.port))
    s.sendall(b"POST /v1/sites/x/surveys HTTP/1.1\r\nHost: x\r\nContent-Length: 99\r\n\r\na")
    start = time.monotonic()
    served.proc.send_signal(signal.SIGTERM)
    assert served.proc.wait(timeout=10) == 0
    assert time.monotonic() - start < 7.0
    s.close()


def _print_figures(served, figures, rss_before, rss_after, poller) -> None:
    print(f"\n[{served.backend}] RLIMIT_AS {HOSTILE_AS_BYTES / 1e9:.2f} GB")
    print(
        f"{'case':44s} status   time s  peak RSS MiB  (+ over the RSS before)  decode worker peak"
    )
    for name, status, seconds, peak, added, worker in figures:
        print(f"{name:44s} {status:6d} {seconds:8.2f} {peak:12.0f}  (+{added:.0f}) {worker:19.0f}")
    print(
        f"RSS before {rss_before:.0f} MiB, after {rss_after:.0f} MiB; /healthz slowest "
        f"{poller.slowest_s:.3f} s over {poller.answers} answers"
    )
