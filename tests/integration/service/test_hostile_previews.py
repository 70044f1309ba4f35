"""Previews and exports a viewer may ask for, against a real `embank serve` under RLIMIT_AS
(issue 27, items 3 and 4): each request alone, then 16 at once. On SQLite: the budget, the
children and the memory are the HTTP layer's, the same on either database; PostgreSQL runs
where SQL behaves differently (leases, LISTEN/NOTIFY, migrations, concurrency) and under the
memory limit in the hostile corpus (test_hostile_corpus.py).

Every one is counted before it starts (service.http.export_budget): a mesh format over the
viewer's cells, a mesh-plan preview over its cell-triangle pairs get 413; what is admitted
runs at most export_per_token at once for the token (429 with Retry-After beyond), the
writers that hold the GIL in a child process (service.http.export_child). Meanwhile
/healthz answers within 0.5 s more than 16 plain reads of the site delay it (the loaded
test machine's baseline, measured first in the same run), no answer is a 5xx, and the peak
resident memory (VmHWM, reset through /proc/<pid>/clear_refs) stays within 300 MB of the
idle server's. Per case the figures are printed (pytest -s).
"""

from __future__ import annotations

import json
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx
import numpy as np
import pytest
from hostile_files import npy
from hostile_server import HealthPoller, client_of, serve_hostile

from embank.design.synthetic import sloping_site
from embank.schemas.hops import solve_request
from tests.support.polling import wait_until

EXAMPLE = Path(__file__).resolve().parents[3] / "examples" / "s-curve.json"
SITE = "previews"
AT_ONCE = 16
MAX_RISE_MIB = 300.0
MAX_STALL_S = 0.5
VIEWER_CELLS = "over the limit of 50,000 cells for role 'viewer' (export_max_cells)"


pytestmark = pytest.mark.timeout(900)


@pytest.fixture(params=["sqlite"])
def served(request, tmp_path):
    yield from serve_hostile(request, tmp_path)


def _site(c: httpx.Client) -> tuple[int, np.ndarray]:
    """The review's 300 x 360-cell site (108,000 cells), its survey and the S-curve design
    with its first revision: (design id, the frame's corners)."""
    ground = sloping_site(resolution_m=0.1)
    frame = ground.frame
    fields = ("origin_x_m", "origin_y_m", "resolution_m", "rows", "cols")
    site = {"name": SITE, "frame": {name: getattr(frame, name) for name in fields}}
    assert c.post("/v1/sites", json=site).status_code == 201
    r = c.post(f"/v1/sites/{SITE}/surveys", content=npy(ground.z_m), params={"format": "npy"})
    assert r.status_code == 201, r.text
    r = c.post(
        f"/v1/sites/{SITE}/designs", json={"name": "S", "spec": json.loads(EXAMPLE.read_text())}
    )
    assert r.status_code == 201, r.text
    design_id = r.json()["id"]
    latest = f"/v1/sites/{SITE}/designs/{design_id}/revisions/latest"
    assert wait_until(lambda: c.get(latest).status_code == 200, deadline_s=60)
    width_m, height_m = frame.cols * frame.resolution_m, frame.rows * frame.resolution_m
    return design_id, np.array([[0.0, 0.0], [width_m, 0.0], [0.0, height_m]])


def _plan_spec(corners: np.ndarray, faces: int) -> dict:
    """A mesh-plan spec of faces copies of one triangle over half the site (~1 kB)."""
    vertices = [[float(x), float(y), 451.0] for x, y in corners]
    return {
        "kind": "mesh_plans",
        "name": "plan",
        "plans": [{"name": "p", "vertices": vertices, "faces": [[0, 1, 2]] * faces}],
    }


def _cases(design_id: int, corners: np.ndarray, viewer: str) -> list[tuple]:
    """(name, request of a client, the status it must get alone, phrase of its answer)."""
    design = f"/v1/sites/{SITE}/designs/{design_id}"

    def preview(fmt: str, spec: dict | None = None, **params):
        body = {"spec": spec} if spec else {}
        return lambda c: c.post(f"{design}/preview", json=body, params={"format": fmt, **params})

    def desired(fmt: str):
        return lambda c: c.get(f"{design}/revisions/1/desired", params={"format": fmt})

    def hops(pointer: str, step: int, **inputs):
        values = {"token": ("Text", [viewer]), "site": ("Text", [SITE]), **inputs}
        body = solve_request(pointer, values | {"step": ("Integer", [step])})
        return lambda c: c.post("/solve", json=body)

    line = [(2.0, 2.0, 0.0), (30.0, 30.0, 0.0)]
    nobody = {"Authorization": ""}  # an anonymous client: no token at all
    tokenless = solve_request(
        "/hops/embankment", {"site": ("Text", [SITE]), "points": ("Point", line)}
    )
    cases = [
        (f"preview {fmt}", preview(fmt), 413, VIEWER_CELLS)
        for fmt in ("stl", "obj", "landxml", "glb", "3dm", "compas", "ply")
    ]
    cases += [
        (f"desired {fmt}", desired(fmt), 413, VIEWER_CELLS) for fmt in ("3dm", "compas", "ply")
    ]
    cases += [
        ("anonymous preview json",
         lambda c: c.post(f"{design}/preview", json={}, params={"format": "json"}, headers=nobody),
         401, "unauthorized"),
        ("anonymous hops embankment",
         lambda c: c.post("/solve", json=tokenless, headers=nobody), 401, "unauthorized"),
        ("hops embankment step 1", hops("/hops/embankment", 1, points=("Point", line)), 413,
         "a Hops mesh output of 108,000 cells is over the limit"),
        ("hops latest revision step 1",
         hops("/hops/latest_revision", 1, design=("Integer", [design_id])), 413,
         "a Hops mesh output of 108,000 cells is over the limit"),
        ("mesh plan of 100 faces (10.8 M pairs)", preview("summary", _plan_spec(corners, 100)),
         413, "10,800,000 cell-triangle pairs, over the limit of 10,000,000"),
        ("mesh plan of 10 faces (1.1 M pairs)", preview("summary", _plan_spec(corners, 10)),
         200, '"free_parameter":"plan"'),
        ("preview json of 108,000 cells", preview("json"), 200, '"desired":'),
        ("preview stl, step 2", preview("stl", step=2), 200, ""),
        # rhino3dm and COMPAS hold the GIL: made in a child process (service.http.export_child)
        ("preview 3dm, step 6", preview("3dm", step=6), 200, ""),
        ("preview compas, step 6", preview("compas", step=6), 200, '"vertex"'),
        ("hops embankment step 6", hops("/hops/embankment", 6, points=("Point", line)), 200,
         '"InnerTree"'),
    ]  # fmt: skip
    return cases


def _client(served, token: str) -> httpx.Client:
    """A client that drops a connection idle for 1 s (the server closes them at 5 s)."""
    return httpx.Client(
        base_url=served.url,
        headers={"Authorization": f"Bearer {token}"},
        timeout=60,
        limits=httpx.Limits(keepalive_expiry=1.0),
    )


def _alone(served, c, name, send, status, phrase, figures) -> None:
    served.reset_peak()
    start = time.monotonic()
    r = send(c)
    figures.append((name, "alone", [r.status_code], time.monotonic() - start, served.peak_mib()))
    print(*figures[-1], flush=True)
    assert r.status_code == status, (name, r.text[:300])
    assert phrase in r.text, (name, r.text[:300])


def _at_once(served, clients: list[httpx.Client], name, send, figures) -> list[int]:
    """A request on each client at the same moment: their statuses."""
    served.reset_peak()
    start = time.monotonic()
    with ThreadPoolExecutor(len(clients)) as pool:
        statuses = sorted(pool.map(lambda c: send(c).status_code, clients))
    figures.append(
        (name, f"{len(clients)} at once", statuses, time.monotonic() - start, served.peak_mib())
    )
    print(*figures[-1], flush=True)
    return statuses


def test_viewer_previews_and_exports_stay_within_memory_and_keep_the_loop(served):
    figures: list[tuple] = []
    stalls: dict[str, float] = {}  # the slowest /healthz during each case
    with client_of(served) as admin:
        design_id, corners = _site(admin)
        viewer = admin.post("/v1/tokens", json={"role": "viewer", "sites": [SITE]}).json()["token"]
        clients = [_client(served, viewer) for _ in range(AT_ONCE)]  # made before the poll
        with client_of(served, viewer) as v:
            cases = _cases(design_id, corners, viewer)
            for _, send, *_ in cases:  # warm: the writers' imports, the design's cache
                send(v)
            idle_mib = served.rss_mib()
            poller = HealthPoller(served.url)
            poller.start()
            try:
                # the stall 16 plain reads cause on this machine now, the baseline of the rest
                poller.slowest_s = 0.0
                _at_once(served, clients, "baseline", lambda c: c.get(f"/v1/sites/{SITE}"), figures)
                baseline_s = poller.slowest_s
                for name, send, status, phrase in cases:
                    poller.slowest_s = 0.0
                    _alone(served, v, name, send, status, phrase, figures)
                    statuses = _at_once(served, clients, name, send, figures)
                    stalls[name] = poller.slowest_s
                    assert max(statuses) < 500, (name, statuses, served.errors())
                    assert set(statuses) <= {status, 429}, (name, statuses)
                    assert status in statuses, (name, statuses)
            finally:
                poller.stop_event.set()
                poller.join(5)
                for c in clients:
                    c.close()
    for name, how, statuses, seconds, peak in figures:
        print(
            f"{name:42s} {how:12s} {seconds:6.2f} s  peak {peak - idle_mib:+7.1f} MiB  {statuses}"
        )
    print(f"idle {idle_mib:.0f} MiB; slowest /healthz: {baseline_s:.3f} s baseline, {stalls}")
    rises = {f"{name} {how}": peak - idle_mib for name, how, _, _, peak in figures}
    assert max(rises.values()) < MAX_RISE_MIB, rises
    assert poller.failures == [], poller.failures
    assert max(stalls.values()) < MAX_STALL_S + baseline_s, (baseline_s, stalls)
