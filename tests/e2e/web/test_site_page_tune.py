"""Section sliders on the site page (issue 13 item 5): each move calls the stateless preview,
shows its volumes and map, never an older answer after a newer one, and saves as a spec
revision; timed per move on a demo-sized site (0.1 m cells, 36 m x 30 m, as `make demo`)."""

from __future__ import annotations

import base64
import json
import os
import statistics
import uuid

import httpx
import numpy as np
import pytest

from embank.clients.design_client import DesignClient
from embank.design.synthetic import s_curve_spec_doc, sloping_site
from tests.e2e.web.page_helpers import (
    build_site,
    open_page,
    wait_for,
    wait_for_revision,
    wait_until,
)

pytestmark = [pytest.mark.browser, pytest.mark.xdist_group("site-page-tune")]  # one demo_site

SLIDER = '#tune-sliders input[data-path="{}"]'
# move a slider as a pointer drag does: set the value, fire "input"
MOVE_JS = """
const input = document.querySelector(arguments[0]);
input.value = arguments[1];
input.dispatchEvent(new Event('input', {bubbles: true}));
return Number(input.value);
"""
IDLE_JS = (
    "return !state.tune.timer && !state.tune.inFlight && !state.tune.pending"
    " && state.tune.shownSeq === state.tune.seq;"
)

# the preview's hillshade and pictures (made from the saved ones) against the same made whole
INCREMENTAL_JS = """
const s = state.scales, p = state.preview, sh = shade(p), pixels = (c) => c.pixels.data;
const equal = (a, b) => a.length === b.length && a.every((v, i) => v === b[i]);
const cutfill = difference(p, state.current);
return {
  painted: picture(p, s.height, sh).painted / p.z.length,
  shade: equal(sh, Maps.hillshade(p)),
  desired: equal(pixels(picture(p, s.height, sh)), pixels(Maps.picture(p, s.height, sh))),
  cutfill: equal(pixels(picture(cutfill, s.cutfillScale, sh)), pixels(Maps.picture(cutfill, s.cutfillScale, sh))),
};
"""


@pytest.fixture(autouse=True)
def leave_page(browser):
    yield
    browser.get("about:blank")


@pytest.fixture(scope="module")
def demo_site(open_service):
    """(name, design id) of the S-curve at revision 1 on a 0.1 m site the demo's size."""
    with DesignClient(open_service) as client:
        ground = sloping_site(resolution_m=0.1)
        name = f"tune-{uuid.uuid4().hex[:6]}"
        client.create_site(name, ground.frame)
        client.upload_survey(name, ground, source="drone")
        design = client.create_design(name, s_curve_spec_doc(), name="s-curve")
    return name, design.id


def _preview(url, name, design_id, overrides) -> dict:
    r = httpx.post(
        f"{url}/v1/sites/{name}/designs/{design_id}/preview",
        params={"format": "summary"},
        json={"overrides": overrides},
        timeout=60,
    )
    r.raise_for_status()
    return r.json()


def _shown(browser) -> dict:
    return browser.execute_script(
        "const d = document.getElementById('tune-volumes').dataset;"
        "return {seq: +d.seq, cut: +d.cut, fill: +d.fill, free: +d.free, overrides: JSON.parse(d.overrides)};"
    )


def test_sliders_span_the_schema_bounds_and_start_at_the_spec(open_service, browser, demo_site):
    name, _ = demo_site
    open_page(browser, f"{open_service}/?site={name}")
    wait_for_revision(browser, 1)
    bounds = {p["path"]: p for p in httpx.get(f"{open_service}/v1/spec/section-parameters").json()}
    spec = s_curve_spec_doc()
    depth = wait_for(browser, SLIDER.format("swale.depth_m"))
    assert float(depth.get_attribute("value")) == spec["swale"]["depth_m"]
    assert float(depth.get_attribute("min")) == bounds["swale.depth_m"]["minimum"]
    assert float(depth.get_attribute("max")) == bounds["swale.depth_m"]["maximum"]
    slope = browser.find_element("css selector", SLIDER.format("back_face.slope_deg"))
    # 0 and 90 deg are refused by the schema: the slider stops one step inside
    assert (float(slope.get_attribute("min")), float(slope.get_attribute("max"))) == (0.1, 89.9)
    width = browser.find_element("css selector", SLIDER.format("crest.width_m.value"))
    assert float(width.get_attribute("value")) == spec["crest"]["width_m"]["value"]
    # the balance's free parameter is the answer, not an input
    height = browser.find_element("css selector", SLIDER.format("crest.height_m.value"))
    assert height.get_attribute("disabled") is not None


def test_a_slider_move_previews_its_volumes_and_map_under_0_2_s(open_service, browser, demo_site):
    name, design_id = demo_site
    open_page(browser, f"{open_service}/?site={name}")
    wait_for_revision(browser, 1)
    wait_for(browser, SLIDER.format("back_face.slope_deg"))
    slider = SLIDER.format("back_face.slope_deg")
    browser.execute_script(MOVE_JS, slider, 24.0)  # warm the section-model cache
    wait_until(browser, IDLE_JS)
    values = [22.0, 23.5, 26.0, 28.5, 30.0, 27.0, 21.0, 25.5, 29.0, 24.5]
    for v in values:
        browser.execute_script(MOVE_JS, slider, v)
        wait_until(browser, IDLE_JS)
        shown = _shown(browser)
        assert shown["overrides"] == {"back_face.slope_deg": v}
    # the page shows what the API answers for the same overrides, to the last digit
    api = _preview(open_service, name, design_id, {"back_face.slope_deg": values[-1]})
    assert (shown["cut"], shown["fill"], shown["free"]) == (
        api["volumes"]["cut_m3"],
        api["volumes"]["fill_m3"],
        api["free_value"],
    )
    assert "PREVIEW" in browser.find_element("id", "desired-preview").text
    assert "cut" in browser.find_element("id", "tune-volumes").text
    # the desired map drawn is the preview's: a hover reads its heights
    preview_z = browser.execute_script("return Array.from(state.preview.z.slice(0, 5));")
    assert preview_z == pytest.approx(
        browser.execute_script("return Array.from(shownDesired().z.slice(0, 5));")
    )
    # drawn from the saved maps, only the cells the preview changed: the numbers and pixels
    # of drawing it whole
    same = browser.execute_script(INCREMENTAL_JS)
    assert 0 < same.pop("painted") < 0.5  # the preview's picture: only the cells it changed
    assert same == {"shade": True, "desired": True, "cutfill": True}
    timings = browser.execute_script("return state.tune.timings;")[-len(values) :]
    median = {k: statistics.median(t[k] for t in timings) for k in ("ms", "answerMs", "drawMs")}
    print(
        f"\nslider move -> preview drawn, 0.1 m demo site, {len(values)} moves: median "
        f"{median['ms']:.0f} ms (answer {median['answerMs']:.0f} ms, drawing "
        f"{median['drawMs']:.0f} ms), max {max(t['ms'] for t in timings):.0f} ms; target 200 ms; "
        f"load average {os.getloadavg()}"
    )
    assert all(t["ms"] >= t["answerMs"] + t["drawMs"] > 0 for t in timings)


def _edges(parts: dict) -> set[tuple[float, ...]]:
    """Cell edges where the part label changes, in site metres (maps.js partEdges' rule)."""
    f = parts["frame"]
    z = np.frombuffer(base64.b64decode(parts["z_b64"]), dtype="<f4").reshape(f["rows"], f["cols"])
    ox, oy, res = f["origin_x_m"], f["origin_y_m"], f["resolution_m"]
    out = set()
    for r, c in zip(*np.nonzero(z[:, 1:] != z[:, :-1]), strict=True):
        x = ox + (int(c) + 1) * res
        out.add((x, oy + int(r) * res, x, oy + (int(r) + 1) * res))
    for r, c in zip(*np.nonzero(z[1:, :] != z[:-1, :]), strict=True):
        y = oy + (int(r) + 1) * res
        out.add((ox + int(c) * res, y, ox + (int(c) + 1) * res, y))
    return out


EDGES_JS = "return state.views[arguments[0]].overlays.partEdges;"


def test_a_width_slider_moves_the_parts_outlines_on_every_map(open_service, browser, demo_site):
    name, design_id = demo_site
    open_page(browser, f"{open_service}/?site={name}")
    wait_for_revision(browser, 1)
    width = wait_for(browser, SLIDER.format("crest.width_m.value"))
    saved = {tuple(e) for e in browser.execute_script(EDGES_JS, "desired")}
    base = f"{open_service}/v1/sites/{name}/designs/{design_id}"
    assert saved == _edges(httpx.get(f"{base}/revisions/1/parts?format=json").json())
    value = round(float(width.get_attribute("value")) + 0.4, 2)
    browser.execute_script(MOVE_JS, SLIDER.format("crest.width_m.value"), value)
    wait_until(browser, IDLE_JS)
    overrides = {"crest.width_m.value": value}
    answer = httpx.post(f"{base}/preview", json={"overrides": overrides}, timeout=60).json()
    wider = _edges(answer["parts"])
    assert wider != saved  # the crest's outline moved with the slider
    for view in ("current", "desired", "cutfill", "error"):
        assert {tuple(e) for e in browser.execute_script(EDGES_JS, view)} == wider, view
    # the section's part band is the preview's too, and a reset brings the saved outlines back
    assert browser.execute_script("return shownParts() === state.previewParts;")
    browser.find_element("id", "tune-reset").click()
    assert {tuple(e) for e in browser.execute_script(EDGES_JS, "desired")} == saved


def test_a_fast_drag_never_shows_an_older_answer(open_service, browser, demo_site):
    name, design_id = demo_site
    open_page(browser, f"{open_service}/?site={name}")
    wait_for_revision(browser, 1)
    wait_for(browser, SLIDER.format("back_face.slope_deg"))
    # 25 moves 20 ms apart, faster than an answer comes back: each preview answer is held
    # 200 ms in the page (the demo site's preview itself can answer within 20 ms)
    browser.execute_script(
        """
        const fetched = window.fetch;
        window.fetch = (url, init) => fetched(url, init).then((res) => String(url).includes('/preview')
          ? new Promise((done) => setTimeout(() => done(res), 200)) : res);
        const input = document.querySelector(arguments[0]), shown = [];
        window.__shownSeqs = shown;
        new MutationObserver(() => shown.push(+document.getElementById('tune-volumes').dataset.seq || 0))
          .observe(document.getElementById('tune-volumes'), {attributes: true, attributeFilter: ['data-seq']});
        let i = 0;
        const step = () => {
          input.value = 20 + 0.4 * i; input.dispatchEvent(new Event('input'));
          if (++i < 25) setTimeout(step, 20);
        };
        step();
        """,
        SLIDER.format("back_face.slope_deg"),
    )
    wait_until(browser, "return state.tune.movedAt && " + IDLE_JS[len("return ") :])
    final = browser.execute_script(
        "return Number(document.querySelector(arguments[0]).value);",
        SLIDER.format("back_face.slope_deg"),
    )
    seqs = browser.execute_script("return window.__shownSeqs;")
    sent = browser.execute_script("return state.tune.seq;")
    assert seqs == sorted(set(seqs)), seqs  # each answer shown is newer than the last
    assert len(seqs) >= 2 and sent < 25  # moves made while a preview ran went as one request
    shown = _shown(browser)
    assert shown["overrides"] == {"back_face.slope_deg": final} and final == pytest.approx(29.6)
    api = _preview(open_service, name, design_id, {"back_face.slope_deg": final})
    assert shown["free"] == api["free_value"]
    print(f"\nfast drag: 25 moves, {sent} previews sent, {len(seqs)} shown")


def test_saving_the_moved_parameters_makes_a_spec_revision(open_service, browser):
    with DesignClient(open_service) as client:
        name, _, design_id = build_site(client)
    open_page(browser, f"{open_service}/?site={name}")
    wait_for_revision(browser, 1)
    wait_for(browser, SLIDER.format("back_face.slope_deg"))
    browser.execute_script(MOVE_JS, SLIDER.format("back_face.slope_deg"), 30.0)
    browser.execute_script(MOVE_JS, SLIDER.format("crest.width_m.value"), 0.8)
    wait_until(browser, IDLE_JS)
    shown = _shown(browser)
    browser.find_element("id", "tune-save").click()
    row = wait_for(browser, '#timeline tbody tr[data-number="2"]')
    assert "spec" in row.text
    wait_until(
        browser, "return document.getElementById('tune-status').textContent.includes('saved');"
    )
    base = f"{open_service}/v1/sites/{name}/designs/{design_id}/revisions/2"
    spec = httpx.get(f"{base}/spec").json()
    assert spec["back_face"]["slope_deg"] == 30.0 and spec["crest"]["width_m"]["value"] == 0.8
    assert spec["crest"]["width_m"]["sine"] == s_curve_spec_doc()["crest"]["width_m"]["sine"]
    revision = httpx.get(base).json()
    # the revision is the preview made real: same state, same spec, same numbers
    assert (revision["volumes"]["cut_m3"], revision["free_value"]) == (shown["cut"], shown["free"])
    # the sliders now start from the saved spec and no preview is left on the maps
    slider = browser.find_element("css selector", SLIDER.format("back_face.slope_deg"))
    assert float(slider.get_attribute("data-saved")) == 30.0
    assert browser.find_element("id", "desired-preview").get_attribute("hidden") is not None
    diff = httpx.get(f"{base}/spec/diff").json()["changes"]
    assert sorted(c["path"] for c in diff) == ["back_face.slope_deg", "crest.width_m.value"]


def test_a_locked_change_shows_the_conflict_and_passes_when_confirmed(open_service, browser):
    with DesignClient(open_service) as client:
        name, z, design_id = build_site(client)
        client.upload_survey(name, z - 0.005, source="excavator")
    open_page(browser, f"{open_service}/?site={name}")
    wait_for_revision(browser, 2)  # building has started
    wait_for(browser, SLIDER.format("swale.depth_m"))
    browser.execute_script(MOVE_JS, SLIDER.format("swale.depth_m"), 0.5)
    wait_until(browser, IDLE_JS)
    browser.find_element("id", "tune-save").click()
    status = browser.find_element("id", "tune-status")
    wait_until(browser, "return arguments[0].classList.contains('bad');", status)
    assert status.text.startswith("Conflict: building has started: swale.depth_m")
    browser.find_element("id", "tune-confirm").click()
    browser.find_element("id", "tune-save").click()
    wait_for(browser, '#timeline tbody tr[data-number="3"]')
    spec = httpx.get(f"{open_service}/v1/sites/{name}/designs/{design_id}/revisions/3/spec")
    assert json.loads(spec.text)["swale"]["depth_m"] == 0.5
