"""The machine on the site page (issue 13 item 2): the revision's planned driving path and
each machine's poses (where it is, its heading, where it has been), live over SSE, from the
API and from a running HTTP worker; screenshots at a desktop and a phone width."""

from __future__ import annotations

import base64
import threading
import uuid

import httpx
import numpy as np
import pytest

from embank.clients.design_client import DesignClient
from embank.worker.http import HttpWorker
from embank.worker.sim import SimExcavator
from tests.e2e.web.page_helpers import (
    READABILITY_JS,
    SCREENSHOTS,
    build_site,
    open_page,
    reset_viewport,
    viewport,
    wait_for_revision,
    wait_until,
)

pytestmark = pytest.mark.browser

# the RGB of the current map's canvas at site point (x, y), in device pixels
PIXEL_JS = """
const view = state.views.current, [sx, sy] = view.screen(arguments[0], arguments[1]);
const dpr = window.devicePixelRatio || 1, ctx = view.canvas.getContext('2d');
return Array.from(ctx.getImageData(Math.round(sx * dpr), Math.round(sy * dpr), 1, 1).data.slice(0, 3));
"""
POSES_JS = "return +document.getElementById('machine-note').dataset.poses === arguments[0];"


@pytest.fixture(autouse=True)
def leave_page(browser):
    yield
    reset_viewport(browser)
    browser.get("about:blank")


def _machine(url: str, headers: dict, site: str, design_id: int) -> str:
    name = f"heap_{uuid.uuid4().hex[:4]}"
    body = {"name": name, "ros_namespace": f"/{name}", "design_id": design_id}
    r = httpx.post(f"{url}/v1/sites/{site}/machines", json=body, headers=headers)
    assert r.status_code == 201, r.text
    return name


def _pose(url, site, name, x, y, heading):
    r = httpx.post(
        f"{url}/v1/sites/{site}/machines/{name}/poses",
        json={"x_m": x, "y_m": y, "heading_rad": heading},
    )
    assert r.status_code == 201, r.text


def _orange(rgb) -> bool:  # the path's #e0710c, shaded by nothing (drawn on top)
    r, g, b = rgb
    return r > 190 and 80 < g < 150 and b < 70


def test_page_draws_the_driving_path_and_the_machines_poses_live(open_service, browser):
    with DesignClient(open_service) as client:
        site, _, design_id = build_site(client)
    base = f"{open_service}/v1/sites/{site}/designs/{design_id}/revisions/1"
    path = httpx.get(f"{base}/driving-path").json()
    xy = np.asarray(path["path_xy_m"])
    name = _machine(open_service, {}, site, design_id)
    start, mid = xy[0], xy[len(xy) // 2]
    _pose(open_service, site, name, *start, 0.0)
    _pose(open_service, site, name, *mid, 1.0)
    open_page(browser, f"{open_service}/?site={site}")
    wait_for_revision(browser, 1)
    wait_until(browser, POSES_JS, 2)
    note = browser.find_element("id", "machine-note").text
    side = "left" if path["offset_m"] >= 0 else "right"
    assert f"{abs(path['offset_m']):.2f} m {side} of the design line" in note
    assert f"Machine {name}: at x {mid[0]:.2f} m, y {mid[1]:.2f} m, heading 57°" in note
    # the path drawn in orange past the machine's track (start -> mid): most samples show it
    arc = np.cumsum(np.r_[0, np.hypot(*np.diff(xy, axis=0).T)])
    shown = 0
    for s_m in np.linspace(0.6, 0.95, 24) * arc[-1]:
        x, y = np.interp(s_m, arc, xy[:, 0]), np.interp(s_m, arc, xy[:, 1])
        near = [(x + dx, y + dy) for dx in (-0.1, 0, 0.1) for dy in (-0.1, 0, 0.1)]
        shown += any(_orange(browser.execute_script(PIXEL_JS, *p)) for p in near)
    assert shown >= 12, (
        shown,
        browser.execute_script(PIXEL_JS, x, y),
    )  # dashes: 8 px of orange, 5 px of gap
    # the machine stands at its newest pose: its dark chassis covers the point
    assert max(browser.execute_script(PIXEL_JS, *mid)) < 70
    # a new pose arrives over SSE and moves it, without a reload
    browser.execute_script("window.__marker = 1;")
    end = xy[-1]
    _pose(open_service, site, name, *end, -1.0)
    wait_until(browser, POSES_JS, 3)
    assert browser.execute_script("return window.__marker;") == 1
    assert max(browser.execute_script(PIXEL_JS, *end)) < 70
    assert (
        f"at x {end[0]:.2f} m, y {end[1]:.2f} m, heading -57°"
        in browser.find_element("id", "machine-note").text
    )
    check_track_gaps(browser)


# a track drawn from poses [x, y, heading, t_ms]: 1 s, then 10 s between poses (the page's
# gap is TRACK_GAP_S = 3 s); then the RGB at each segment's middle with and without the track
TRACK_JS = """
const poses = arguments[0], mids = arguments[1], pixels = (pts) => pts.map(([x, y]) => {
  const view = state.views.current, [sx, sy] = view.screen(x, y), dpr = window.devicePixelRatio || 1;
  const out = [];
  for (const dx of [-1, 0, 1]) for (const dy of [-1, 0, 1])
    out.push(Array.from(view.canvas.getContext('2d').getImageData(Math.round(sx * dpr) + dx, Math.round(sy * dpr) + dy, 1, 1).data.slice(0, 3)));
  return out;
});
const kept = state.tracks;
state.tracks = {}; showMachines();
const without = pixels(mids);
state.tracks = { t: { name: "t", poses, lastId: 0 } }; showMachines();
const drawn = pixels(mids), runs = Maps.trackRuns(poses, 3).map((r) => r.length);
const note = document.getElementById('machine-note').textContent;
state.tracks = kept; showMachines();
return { without, drawn, runs, note };
"""
TRACK_RGB = (0x0F, 0x76, 0x6E)


def check_track_gaps(browser) -> None:
    """The track is a polyline in time order, broken where no pose came for over 3 s."""
    poses = [[3.0, 6.0, 0.0, 0], [7.0, 6.0, 0.0, 1000], [31.0, 4.0, 0.0, 11000]]
    mids = [[5.0, 6.0], [19.0, 5.0]]  # of the joined segment and of the one across the gap
    got = browser.execute_script(TRACK_JS, poses, mids)
    assert got["runs"] == [2, 1]
    assert "3 poses in 2 runs (1 gap of over 3 s)" in got["note"], got["note"]
    near = lambda rgb: sum(abs(a - b) for a, b in zip(rgb, TRACK_RGB, strict=True)) < 30  # noqa: E731
    assert any(near(p) for p in got["drawn"][0]), got["drawn"][0]  # joined: drawn
    assert got["drawn"][1] == got["without"][1]  # across the gap: nothing drawn


@pytest.mark.parametrize(
    ("label", "width", "height", "scale", "mobile"),
    [("desktop-1400x900", 1400, 900, 1, False), ("phone-390x844", 390, 844, 2, True)],
)
def test_a_running_worker_moves_the_machine_on_the_page(
    secured_service, browser, label, width, height, scale, mobile
):
    url, token = secured_service
    headers = {"Authorization": f"Bearer {token}"}
    with DesignClient(url, token) as client:
        site, _, design_id = build_site(client)
    name = _machine(url, headers, site, design_id)
    viewport(browser, width, height, scale=scale, mobile=mobile)
    open_page(browser, f"{url}/?site={site}&token={token}")
    wait_for_revision(browser, 1)
    wait_until(browser, "return document.getElementById('live').textContent === 'live';")
    worker = HttpWorker(
        url,
        token=token,
        site=site,
        machine=SimExcavator(seed=0),
        publish_hz=10.0,
        max_cycles=4,
        machine_name=name,
    )
    stop = threading.Event()
    thread = threading.Thread(target=worker.run, args=(stop,), daemon=True)
    thread.start()
    try:
        thread.join(120)
        assert not thread.is_alive() and worker.poses_sent >= 2, worker.last_error
        wait_until(browser, POSES_JS, worker.poses_sent)
    finally:
        stop.set()
    browser.find_element("id", "maps").location_once_scrolled_into_view  # noqa: B018
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    shot = SCREENSHOTS / f"site-page-machine-{label}.png"
    browser.save_screenshot(str(shot))
    browser.execute_script("window.scrollTo(0, 0);")
    full = browser.execute_cdp_cmd(
        "Page.captureScreenshot", {"format": "png", "captureBeyondViewport": True}
    )
    (SCREENSHOTS / f"site-page-machine-{label}-full.png").write_bytes(
        base64.b64decode(full["data"])
    )
    print(f"screenshots: {shot} and its -full.png beside it")
    assert browser.execute_script("return window.innerWidth;") == width
    assert browser.execute_script(READABILITY_JS) == []
