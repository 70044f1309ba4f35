"""The site page in headless Chromium on a real service: live updates, readable maps, hover
values equal to the API's cells, the section, the timeline, downloads, uploads, designs,
roles, and screenshots at a desktop and a phone width checked for readable sizes."""

from __future__ import annotations

import io
import json
import uuid
from datetime import datetime
from zoneinfo import ZoneInfo

import httpx
import numpy as np
import pytest

from embank.clients.design_client import DesignClient
from embank.design.synthetic import s_curve_spec_doc
from embank.fabrication.pictures import ERROR_COLOURS, ERROR_LIMIT_M
from embank.terrain.frame import MapFrame
from embank.terrain.part_colours import PART_RGB, part_colours_hex
from tests.e2e.web.page_helpers import (
    READABILITY_JS,
    SCREENSHOTS,
    allow_downloads,
    build_site,
    downloaded,
    hover,
    open_page,
    reset_viewport,
    viewport,
    wait_for,
    wait_for_revision,
    wait_until,
)
from tests.support import polling

pytestmark = [pytest.mark.browser, pytest.mark.xdist_group("site-page")]  # one worked_site

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(autouse=True)
def leave_page(browser):
    """Leave the page after each test: its pagehide handler closes the event stream."""
    yield
    reset_viewport(browser)
    browser.get("about:blank")


@pytest.fixture(scope="module")
def worked_site(open_service):
    """(name, design id, current heights): a design at revision 2 after an excavator survey
    that lowered a band of the site by 0.3 m."""
    with DesignClient(open_service) as client:
        name, z, design_id = build_site(client)
        worked = z.copy()
        worked[60:80, 40:120] -= 0.3
        client.upload_survey(name, worked, source="excavator")
        assert polling.wait_until(
            lambda: client.design(name, design_id).latest_revision == 2, deadline_s=60
        ), "the excavator survey made no revision 2"
    return name, design_id, worked


def npy(url: str, path: str, token: str | None = None) -> np.ndarray:
    headers = {"Authorization": f"Bearer {token}"} if token else {}
    answer = httpx.get(f"{url}{path}", params={"format": "npy"}, headers=headers, timeout=30)
    answer.raise_for_status()
    return np.load(io.BytesIO(answer.content))


def test_page_shows_a_new_revision_live_after_a_survey_upload(open_service, browser):
    with DesignClient(open_service) as client:
        name, z, design_id = build_site(client)
        open_page(browser, f"{open_service}/?site={name}")
        wait_for_revision(browser, 1)
        wait_until(browser, "return document.getElementById('live').textContent === 'live';")
        marker = uuid.uuid4().hex
        browser.execute_script("window.__marker = arguments[0];", marker)
        lowered = z.copy()
        lowered[10:20, 10:30] -= 0.2
        survey = client.upload_survey(name, lowered, source="excavator")
        row = wait_for(browser, '#timeline tbody tr[data-number="2"]')
    assert "survey" in row.text
    assert browser.execute_script("return window.__marker;") == marker  # no reload
    # the lowered block (10 x 20 cells) shows as the cells the last survey changed
    wait_until(
        browser,
        "return document.getElementById('machine-note').textContent.includes('200 cells changed');",
    )
    # each event one line in words, from its payload
    lines = browser.execute_script(
        "return [...document.querySelectorAll('#events li')]"
        ".map((li) => [li.dataset.kind, li.querySelector('.line').textContent]);"
    )
    assert ["survey", f"survey {survey.id} from excavator stored"] in lines
    start = f"revision 2 of design {design_id} from survey {survey.id} after a new survey, "
    assert any(kind == "revision" and line.startswith(start) for kind, line in lines), lines
    assert not any(line.startswith("{") for _, line in lines)
    # the page's part colours are the API's one table (terrain/part_colours.py)
    colours = httpx.get(f"{open_service}/v1/spec/part-colours", timeout=10).json()
    assert colours == part_colours_hex()
    swatches = browser.execute_script(
        "return Object.fromEntries([...document.querySelectorAll('.swatch[data-part]')]"
        ".map((s) => [s.dataset.part, getComputedStyle(s).backgroundColor]));"
    )
    assert swatches == {p.key: "rgb({}, {}, {})".format(*rgb) for p, rgb in PART_RGB.items()}


def test_hover_shows_x_y_and_the_cells_values_from_the_api(open_service, browser, worked_site):
    name, design_id, worked = worked_site
    base = f"/v1/sites/{name}/designs/{design_id}"
    desired = npy(open_service, f"{base}/revisions/2/desired")
    error = npy(open_service, f"{base}/progress/error-map")
    parts = npy(open_service, f"{base}/revisions/2/parts")
    open_page(browser, f"{open_service}/?site={name}")
    wait_for_revision(browser, 2)
    canvas = browser.find_element("id", "desired-map")
    names = ["outside", "swale", "front face", "crest", "back face"]
    for dx, dy in ((0, 0), (-90, 40), (120, -60)):
        hover(browser, canvas, dx, dy)
        readout = browser.find_element("id", "hover")
        row, col = int(readout.get_attribute("data-row")), int(readout.get_attribute("data-col"))
        text = readout.text
        x = float(text.split("x ")[1].split(" m")[0])
        y = float(text.split("y ")[1].split(" m")[0])
        # the cell holds x, y (as far as the readout's centimetres tell)
        assert abs(x - (col + 0.5) * 0.2) <= 0.105 and abs(y - (row + 0.5) * 0.2) <= 0.105, text
        assert f"current {worked[row, col]:.3f} m" in text
        assert f"desired {desired[row, col]:.3f} m" in text
        assert f"cut/fill {desired[row, col] - worked[row, col]:+.3f} m" in text
        assert f"error {error[row, col]:+.3f} m" in text
        assert f"part {names[parts[row, col]]}" in text


def test_maps_share_scales_and_zoom_and_pan(open_service, browser, worked_site):
    name, _, _ = worked_site
    open_page(browser, f"{open_service}/?site={name}")
    wait_for_revision(browser, 2)
    legend = lambda el: browser.execute_script(  # noqa: E731
        "const d = document.getElementById(arguments[0]).dataset; return [d.scale, +d.lo, +d.hi];",
        el,
    )
    assert legend("current-legend") == legend("desired-legend")
    assert legend("current-legend")[0] == "height"
    assert legend("error-legend") == ["error", -ERROR_LIMIT_M, ERROR_LIMIT_M]
    assert legend("cutfill-legend")[0] == "cutfill"
    # the error in the paper's colours: the very stops of the service's error picture
    stops = browser.execute_script("return Maps.errorScale().stops;")
    assert [tuple(s) for s in stops] == [tuple(s) for s in ERROR_COLOURS]
    assert "[m]" in browser.find_element("id", "current-legend").text
    ticks = browser.find_elements("css selector", "#error-legend .ticks span")
    assert [t.text for t in ticks] == ["-0.15", "-0.10", "-0.05", "0.00", "0.05", "0.10", "0.15"]
    canvas = browser.find_element("id", "current-map")
    bar = lambda: float(canvas.get_attribute("data-scale-bar-m"))  # noqa: E731
    whole = bar()
    for _ in range(3):
        browser.find_element("id", "zoom-in").click()
    assert bar() < whole
    # a drag moves the site under the pointer: the same pixel now shows another cell
    hover(browser, canvas, 0, 0)
    before = browser.find_element("id", "hover").get_attribute("data-col")
    from selenium.webdriver.common.action_chains import ActionChains

    ActionChains(browser).move_to_element_with_offset(canvas, 0, 0).click_and_hold().move_by_offset(
        -60, 0
    ).release().perform()
    hover(browser, canvas, 0, 0)
    after = browser.find_element("id", "hover").get_attribute("data-col")
    assert int(after) > int(before)
    browser.find_element("id", "zoom-reset").click()
    assert bar() == whole


def test_section_at_a_station_with_a_stated_vertical_exaggeration(
    open_service, browser, worked_site
):
    name, _, _ = worked_site
    open_page(browser, f"{open_service}/?site={name}")
    wait_for_revision(browser, 2)
    canvas = browser.find_element("id", "current-map")
    hover(browser, canvas, 40, 30)
    browser.find_element("id", "current-map").click()
    label = browser.find_element("id", "section-label").text
    assert label.startswith("across the design line at station"), label
    svg = browser.find_element("id", "section")
    for kind in ("original", "current", "desired"):
        assert svg.find_elements("css selector", f"path.{kind}"), kind
    assert svg.find_elements("css selector", "rect.part-2"), "the front face shows in the band"
    stated = browser.find_element("id", "exaggeration-used").text
    assert stated.startswith("drawn at vertical exaggeration ") and stated.split()[4].endswith(":1")
    from selenium.webdriver.support.ui import Select

    Select(browser.find_element("id", "exaggeration")).select_by_value("1")
    assert svg.get_attribute("data-exaggeration") == "1"
    assert "1:1 (true to scale)" in browser.find_element("id", "exaggeration-used").text
    texts = [t.text for t in svg.find_elements("css selector", "text")]
    assert "height [m]" in texts and "distance along the section A \u2192 B [m]" in texts
    # axis labels are written exactly: a 2.5 m step keeps its decimal
    labels = "const t = Maps.ticks(0, 10, 4); return t.values.map((v) => Maps.label(v, t.step));"
    assert browser.execute_script(labels) == ["0.0", "2.5", "5.0", "7.5", "10.0"]
    # distance labels evenly spaced, at the desktop and at a phone width
    for width in (None, 390):
        if width is not None:
            viewport(browser, width, 844)
            wait_until(browser, "return arguments[0].viewBox.baseVal.width < 400;", svg)
        along = [
            float(t.text)
            for t in svg.find_elements("css selector", "text[text-anchor='middle']")
            if t.text.replace(".", "").isdigit()
        ]
        steps = np.diff(along)
        assert len(along) >= 3 and np.allclose(steps, steps[0]), along
    tops = [t for t in texts if t.startswith("design top ") and t.endswith(" m")]
    assert len(tops) == 1, texts  # the highest desired point on the design is labelled


def test_timeline_axes_follow_the_values_not_zero(open_service, browser, worked_site):
    name, design_id, _ = worked_site
    with DesignClient(open_service) as client:
        revisions = client.revisions(name, design_id)
    open_page(browser, f"{open_service}/?site={name}")
    wait_for_revision(browser, 2)
    cut = [r.volumes["cut_m3"] for r in revisions] + [r.volumes["fill_m3"] for r in revisions]
    ticks = [
        float(t.text)
        for t in browser.find_elements("css selector", "#volumes text[text-anchor='end']")
        if t.text.replace(".", "").replace("-", "").isdigit()
    ]
    assert min(ticks) > 0.5 * min(cut), (ticks, cut)  # not from 0
    assert min(ticks) <= min(cut) and max(ticks) >= 0.9 * max(cut)
    assert len(browser.find_elements("css selector", "#error-chart path.line")) >= 2
    row = browser.find_element("css selector", '#timeline tbody tr[data-number="2"]').text
    assert "survey" in row and "front face" in row
    parts = browser.find_elements("css selector", "#progress-parts tbody tr")
    assert {p.get_attribute("data-part") for p in parts} >= {"swale", "front_face"}


def test_downloads_of_the_desired_surface_in_every_format_under_the_apis_name(
    open_service, browser, worked_site, tmp_path
):
    name, design_id, _ = worked_site
    allow_downloads(browser, tmp_path)
    open_page(browser, f"{open_service}/?site={name}")
    wait_for_revision(browser, 2)
    starts = {
        "3dm": b"3D Geometry File Format",
        "compas": b"{",
        "ply": b"ply",
        "obj": None,
        "stl": None,
        "glb": b"glTF",
        "landxml": b"<?xml",
        "tif": b"II*\x00",
        "npy": b"\x93NUMPY",
        "json": b'{"frame"',
        "png": PNG,
    }
    buttons = browser.find_elements("css selector", "#downloads button")
    assert [b.get_attribute("data-format") for b in buttons] == list(starts)
    for button in buttons:
        fmt = button.get_attribute("data-format")
        api = httpx.get(
            f"{open_service}/v1/sites/{name}/designs/{design_id}/revisions/2/desired",
            params={"format": fmt},
            timeout=60,
        )
        file = api.headers["content-disposition"].split('filename="')[1].rstrip('"')
        assert file.startswith(f"{name}-d{design_id}-r2-desired"), file
        button.click()
        data = downloaded(tmp_path, file)  # saved under the API's name
        assert data == api.content, fmt
        if starts[fmt] is not None:
            assert data.startswith(starts[fmt]), (fmt, data[:16])
        status = browser.find_element("id", "download-status")
        wait_until(browser, "return arguments[0].dataset.format === arguments[1];", status, fmt)
        assert status.get_attribute("data-name") == file
        assert status.get_attribute("data-type") == api.headers["content-type"].split(";")[0]


def _dated(at: str, zone: str) -> str:
    """An ISO time as the page dates it: "Fri 25 Dec 2026 14:05 CET" in zone."""
    local = datetime.fromisoformat(at).astimezone(ZoneInfo(zone))
    return f"{local:%a} {local.day} {local:%b} {local.year} {local:%H:%M} {local.tzname()}"


def _api_name(answer: httpx.Response) -> str:
    return answer.headers["content-disposition"].split('filename="')[1].rstrip('"')


def test_dated_timeline_in_local_time_filtered_with_its_csv_and_the_report(
    open_service, browser, worked_site, tmp_path
):
    name, design_id, _ = worked_site
    zone = "Europe/Zurich"  # CET in December: the page's zone, not the service's UTC
    browser.execute_cdp_cmd("Emulation.setTimezoneOverride", {"timezoneId": zone})
    allow_downloads(browser, tmp_path)
    try:
        open_page(browser, f"{open_service}/?site={name}")
        wait_for_revision(browser, 2)
        timeline = f"{open_service}/v1/sites/{name}/timeline"
        rows_js = (
            "return [...document.querySelectorAll('#site-timeline tbody tr')]"
            ".map((tr) => [+tr.dataset.event, tr.cells[0].textContent, tr.dataset.kind,"
            " tr.dataset.source, tr.cells[4].textContent]);"
        )

        def shown(params: dict) -> list:
            """The page's rows once they are the API's entries for params, newest first."""
            entries = httpx.get(timeline, params=params, timeout=30).json()["entries"]
            want = [
                [e["event_id"], _dated(e["at"], zone), e["kind"], e["source"] or "", e["sentence"]]
                for e in reversed(entries)
            ]
            wait_until(browser, f"{rows_js[:-1]}.length === arguments[0];", len(want))
            assert browser.execute_script(rows_js) == want
            return want

        every = shown({})
        kinds = {row[2] for row in every}
        assert {"survey", "revision", "checks"} <= kinds, kinds
        assert every[0][1].endswith(" CET") and every[0][1][:3] in ("Thu", "Fri", "Sat")
        assert "Europe/Zurich, CET" in browser.find_element("id", "site-timeline-zone").text
        # the revision table is dated the same way
        revision_time = browser.find_element(
            "css selector", '#timeline tbody tr[data-number="2"] td:nth-child(2)'
        )
        assert revision_time.text == _dated(revision_time.get_attribute("title"), zone)
        from selenium.webdriver.support.ui import Select

        # by source: only the drone's surveys (revisions and checks stay), then by design
        Select(browser.find_element("id", "site-timeline-source")).select_by_value("drone")
        drone = shown({"source": "drone"})
        assert {r[3] for r in drone if r[2] == "survey"} == {"drone"}
        assert len(drone) == len(every) - 1  # the excavator's survey left out
        Select(browser.find_element("id", "site-timeline-source")).select_by_value("")
        Select(browser.find_element("id", "site-timeline-design")).select_by_value(str(design_id))
        shown({"design": design_id})
        # the CSV of the timeline as filtered, under the API's name
        csv = httpx.get(timeline, params={"design": design_id, "format": "csv"}, timeout=30)
        browser.find_element("id", "site-timeline-csv").click()
        assert downloaded(tmp_path, _api_name(csv)) == csv.content
        # the report of the shown revision: the PDF button and the HTML link, under the
        # API's names (the API asked once: a report takes seconds to make)
        report = f"{open_service}/v1/sites/{name}/designs/{design_id}/revisions/2/report"
        pdf = httpx.get(report, params={"format": "pdf"}, timeout=120)
        assert pdf.status_code == 200, pdf.text
        status = browser.find_element("id", "download-status")
        for control, fmt, start in (
            ("report-pdf", "pdf", b"%pdf-"),
            ("report-html", "html", b"<!doctype html"),
        ):
            browser.find_element("id", control).click()
            file = _api_name(pdf).removesuffix(".pdf") + f".{fmt}"
            assert downloaded(tmp_path, file).lstrip().lower().startswith(start), file
            wait_until(
                browser,
                "return arguments[0].dataset.format === arguments[1];",
                status,
                f"report-{fmt}",
            )
            assert status.get_attribute("data-name") == file
        assert status.get_attribute("data-type").startswith("text/html")
        # and a report button on each revision's row
        row = browser.find_element("css selector", '#timeline tbody tr[data-number="1"]')
        assert row.find_element("css selector", "button.report-pdf").text == "PDF"
        assert (
            row.find_element("css selector", "a.report-html")
            .get_attribute("href")
            .endswith(f"/designs/{design_id}/revisions/1/report?format=html")
        )
    finally:
        browser.execute_cdp_cmd("Emulation.setTimezoneOverride", {"timezoneId": ""})


def test_survey_upload_from_the_page_shows_progress_and_a_new_revision(
    open_service, browser, tmp_path
):
    with DesignClient(open_service) as client:
        name, z, design_id = build_site(client)
    path = tmp_path / "survey.npy"
    np.save(path, (z + 0.02).astype(np.float32))
    open_page(browser, f"{open_service}/?site={name}")
    wait_for_revision(browser, 1)
    # a slow uplink (about 200 kB/s), so the 108 kB body sends in several steps
    browser.execute_cdp_cmd("Network.enable", {})
    browser.execute_cdp_cmd(
        "Network.emulateNetworkConditions",
        {"offline": False, "latency": 20, "downloadThroughput": -1, "uploadThroughput": 200_000},
    )
    try:
        browser.find_element("id", "upload-file").send_keys(str(path))
        browser.find_element("css selector", "#upload-form button[type=submit]").click()
        status = browser.find_element("id", "upload-status")
        wait_until(browser, "return arguments[0].textContent.includes('accepted');", status)
    finally:
        browser.execute_cdp_cmd(
            "Network.emulateNetworkConditions",
            {"offline": False, "latency": 0, "downloadThroughput": -1, "uploadThroughput": -1},
        )
    steps = browser.execute_script("return window.__uploadProgress;")
    assert steps[-1] == 1 and len(steps) >= 2 and steps == sorted(steps), steps
    assert browser.find_element("id", "upload-progress").get_attribute("value") == "1"
    with DesignClient(open_service) as client:
        surveys = client.surveys(name)
    assert status.text == f"survey #{surveys[-1].id} accepted"
    assert surveys[-1].source == "drone"
    wait_for_revision(browser, 2)


def test_design_from_a_spec_file_then_archived(open_service, browser, tmp_path):
    with DesignClient(open_service) as client:
        name, _, first = build_site(client)
    spec = tmp_path / "s-curve.json"
    spec.write_text(json.dumps(s_curve_spec_doc()))
    open_page(browser, f"{open_service}/?site={name}")
    wait_for_revision(browser, 1)
    browser.find_element("id", "design-name").send_keys("second s-curve")
    browser.find_element("id", "design-spec").send_keys(str(spec))
    browser.find_element("css selector", "#design-form button[type=submit]").click()
    status = browser.find_element("id", "design-status")
    wait_until(browser, "return arguments[0].textContent.includes('created');", status)
    with DesignClient(open_service) as client:
        designs = client.designs(name)
    new = designs[-1]
    assert new.id != first and new.name == "second s-curve"
    assert status.text == f"design {new.id} created"
    assert browser.find_element("id", "design-select").get_attribute("value") == str(new.id)
    wait_for_revision(browser, 1)
    archive = browser.find_element("id", "archive-button")
    assert archive.text == f"archive design {new.id}"
    archive.click()
    archived = browser.find_element("id", "archive-status")
    wait_until(browser, "return arguments[0].textContent.endsWith('archived');", archived)
    with DesignClient(open_service) as client:
        assert client.design(name, new.id).state == "archived"
    assert archive.text == f"make design {new.id} active again"


def test_a_refused_design_shows_the_apis_problem_detail(open_service, browser, tmp_path):
    with DesignClient(open_service) as client:
        name, _, _ = build_site(client)
    bad = s_curve_spec_doc()
    bad["soil"]["swell_factor"] = -1
    spec = tmp_path / "bad.json"
    spec.write_text(json.dumps(bad))
    problem = httpx.post(
        f"{open_service}/v1/sites/{name}/designs", json={"name": "bad", "spec": bad}, timeout=60
    )
    assert problem.status_code == 422
    want = f"{problem.json()['title']}: {problem.json()['detail']}"
    open_page(browser, f"{open_service}/?site={name}")
    browser.find_element("id", "design-name").send_keys("bad")
    browser.find_element("id", "design-spec").send_keys(str(spec))
    browser.find_element("css selector", "#design-form button[type=submit]").click()
    status = browser.find_element("id", "design-status")
    wait_until(browser, "return arguments[0].classList.contains('bad');", status)
    assert status.text == want


@pytest.mark.parametrize(
    ("role", "upload", "design"),
    [("viewer", False, False), ("excavator", True, False), ("designer", True, True)],
)
def test_the_page_shows_only_what_the_tokens_role_may_do(
    secured_service, browser, role, upload, design
):
    url, admin = secured_service
    with DesignClient(url, admin) as client:
        name = f"roles-{uuid.uuid4().hex[:6]}"
        client.create_site(name, MapFrame(0.0, 0.0, 1.0, 3, 4))
        token = client.create_token(role, [name])
    me = httpx.get(f"{url}/v1/tokens/me", headers={"Authorization": f"Bearer {token}"}).json()
    assert me["role"] == role and me["sites"] == [name]
    open_page(browser, f"{url}/?site={name}&token={token}")
    assert browser.find_element("id", "role").text == f"role: {role}"
    assert browser.find_element("id", "upload-form").is_displayed() is upload
    assert browser.find_element("id", "design-form").is_displayed() is design
    assert browser.find_element("id", "archive-button").is_displayed() is design
    assert browser.find_element("id", "tune-panel").is_displayed() is design
    assert browser.find_element("id", "read-only").is_displayed() is (not upload)


def test_page_with_a_token_reads_the_stream_with_its_header(secured_service, browser):
    url, token = secured_service
    with DesignClient(url, token) as client:
        name, z, _ = build_site(client)
        open_page(browser, f"{url}/?site={name}&token={token}")
        wait_for_revision(browser, 1)
        wait_until(browser, "return document.getElementById('live').textContent === 'live';")
        assert "token" not in browser.current_url  # the secret does not stay in the address
        client.upload_survey(name, z + 0.02, source="drone")
        wait_for_revision(browser, 2)


def test_page_without_a_token_asks_for_one(secured_service, browser):
    url, _ = secured_service
    browser.get(f"{url}/")
    browser.execute_script("sessionStorage.clear();")
    browser.get(f"{url}/")
    message = wait_for(browser, "#message:not([hidden])")
    assert "token" in message.text


def test_page_of_a_site_without_designs_says_so(open_service, browser):
    with DesignClient(open_service) as client:
        name = f"empty-{uuid.uuid4().hex[:6]}"
        client.create_site(name, MapFrame(0.0, 0.0, 1.0, 3, 4))
    open_page(browser, f"{open_service}/?site={name}")
    wait_until(
        browser, "return document.getElementById('progress-text').textContent === 'no design yet';"
    )
    assert browser.find_element("id", "site-select").get_attribute("value") == name
    assert browser.find_element("id", "message").get_attribute("hidden") is not None


def test_readability_check_finds_small_text_and_shrunk_canvases(open_service, browser):
    browser.get(f"{open_service}/")
    browser.execute_script(
        "const p = document.createElement('p'); p.style.fontSize = '9px'; p.textContent = 'tiny';"
        "const c = document.createElement('canvas'); c.id = 'shrunk'; c.width = 400; c.style.width = '100px';"
        "document.body.append(p, c);"
    )
    bad = browser.execute_script(READABILITY_JS)
    assert any('"tiny"' in b for b in bad) and any(b.startswith("shrunk") for b in bad), bad


# the page's height before issue 30 (one column of panels, maps below the actions): px
HEIGHT_BEFORE_PX = {"desktop-1400x900": 4635, "phone-390x844": 7740}
BOX_JS = (
    "const r = arguments[0].getBoundingClientRect(); return [r.left, r.top, r.width, r.height];"
)


def tap(browser, element, fx: float = 0.5, fy: float = 0.5) -> None:
    """A finger's tap at (fx, fy) of the element's box (CDP touch events, as a touch screen
    sends them: pointerdown, pointerup and pointerleave of pointerType touch)."""
    element.location_once_scrolled_into_view  # noqa: B018
    left, top, width, height = browser.execute_script(BOX_JS, element)
    point = {"x": left + fx * width, "y": top + fy * height}
    browser.execute_cdp_cmd(
        "Input.dispatchTouchEvent", {"type": "touchStart", "touchPoints": [point]}
    )
    browser.execute_cdp_cmd("Input.dispatchTouchEvent", {"type": "touchEnd", "touchPoints": []})


def swipe(browser, element, up_px: int) -> None:
    """A finger moving up_px CSS px up from the middle of the element's box, in 10 px steps."""
    left, top, width, height = browser.execute_script(BOX_JS, element)
    x, y = left + width / 2, top + height / 2
    touch = lambda kind, points: browser.execute_cdp_cmd(  # noqa: E731
        "Input.dispatchTouchEvent", {"type": kind, "touchPoints": points}
    )
    touch("touchStart", [{"x": x, "y": y}])
    for step in range(1, up_px // 10 + 1):
        touch("touchMove", [{"x": x, "y": y - 10 * step}])
    touch("touchEnd", [])


def check_layout(browser, label: str, worked: np.ndarray) -> None:
    """A map in the first screen, tap readouts on the map and the section, a panel folding
    away; the page shorter than before."""
    wait_for(browser, "#site-timeline tbody tr")
    height = browser.execute_script("return document.documentElement.scrollHeight;")
    print(f"page height {label}: {height} px (before: {HEIGHT_BEFORE_PX[label]} px)")
    assert height < HEIGHT_BEFORE_PX[label]
    inner = browser.execute_script("return window.innerHeight;")
    assert browser.execute_script(BOX_JS, browser.find_element("id", "current-map"))[1] < inner
    # a tap on the map reads the cell out, and the readout stays once the finger is lifted
    browser.execute_cdp_cmd("Emulation.setTouchEmulationEnabled", {"enabled": True})
    try:
        # a finger swiping up over a map scrolls the page and leaves the map as it was
        view = "return [window.scrollY, state.shared.view.cx, state.shared.view.cy];"
        before = browser.execute_script(view)
        swipe(browser, browser.find_element("id", "current-map"), 200)
        after = browser.execute_script(view)
        assert after[0] >= before[0] + 150 and after[1:] == before[1:], (before, after)
        tap(browser, browser.find_element("id", "current-map"), 0.55, 0.45)
        readout = browser.find_element("id", "hover")
        wait_until(browser, "return arguments[0].dataset.row !== undefined;", readout)
        row, col = int(readout.get_attribute("data-row")), int(readout.get_attribute("data-col"))
        assert f"current {worked[row, col]:.3f} m" in readout.text, readout.text
        assert f"(row {row}, col {col})" in readout.text
        # a tap on the last map, screens below the readout: the readout stays in sight
        tap(browser, browser.find_element("id", "error-map"), 0.5, 0.5)
        wait_until(browser, "return arguments[0].textContent.includes(' error ');", readout)
        top = browser.execute_script(BOX_JS, readout)[1]
        assert 0 <= top < inner, top
        section = browser.find_element("id", "section")
        tap(browser, section, 0.5, 0.5)
        said = browser.find_element("id", "section-readout")
        wait_until(browser, "return arguments[0].dataset.distance !== undefined;", said)
        assert " m from A \u00b7 original " in said.text and " \u00b7 current " in said.text, (
            said.text
        )
        assert section.find_elements("css selector", "line.probe")
        # a tap beside a chart's point reads its value out (its tooltip, which a finger cannot hover)
        chart = browser.find_element("id", "volumes")
        point = chart.find_elements("css selector", "circle.fill")[-1]
        x, y, w, h = browser.execute_script(BOX_JS, point)
        left, top, width, height = browser.execute_script(BOX_JS, chart)
        tap(browser, chart, (x + w / 2 - 8 - left) / width, (y + h / 2 + 6 - top) / height)
        title = point.find_element("css selector", "title").get_attribute("textContent")
        assert title.startswith("revision 2: fill ")
        wait_until(
            browser,
            "return arguments[0].dataset.point === arguments[1];",
            browser.find_element("id", "chart-readout"),
            title,
        )
    finally:
        browser.execute_cdp_cmd("Emulation.setTouchEmulationEnabled", {"enabled": False})
    # the section panel folds away by its heading and back; the page remembers it
    summary = browser.find_element("css selector", "#section-panel summary")
    browser.execute_script("arguments[0].scrollIntoView({block: 'center'});", summary)
    below = browser.find_element("id", "timeline-panel")  # the panel under it moves up
    top = browser.execute_script(BOX_JS, below)[1]
    summary.click()
    assert not section.is_displayed()
    assert browser.execute_script(BOX_JS, below)[1] < top - 200
    kept = "return localStorage.getItem('embank-fold:section-panel');"
    assert browser.execute_script(kept) == "closed"
    summary.click()
    assert section.is_displayed() and browser.execute_script(kept) == "open"
    browser.execute_script("localStorage.clear();")


@pytest.mark.parametrize(
    ("label", "width", "height", "scale", "mobile"),
    [("desktop-1400x900", 1400, 900, 1, False), ("phone-390x844", 390, 844, 2, True)],
)
def test_screenshots_are_readable(
    open_service, browser, worked_site, label, width, height, scale, mobile
):
    name, _, worked = worked_site
    viewport(browser, width, height, scale=scale, mobile=mobile)
    open_page(browser, f"{open_service}/?site={name}")
    wait_for_revision(browser, 2)
    check_layout(browser, label, worked)
    browser.execute_script("window.scrollTo(0, 0);")
    desired = browser.find_element("id", "desired-map")
    browser.execute_script("arguments[0].scrollIntoView({block: 'center'});", desired)
    hover(browser, desired, 10, 10)
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    shot = SCREENSHOTS / f"site-page-{label}.png"
    browser.save_screenshot(str(shot))
    # the whole page too, for review
    full = browser.execute_cdp_cmd(
        "Page.captureScreenshot", {"format": "png", "captureBeyondViewport": True}
    )
    import base64

    (SCREENSHOTS / f"site-page-{label}-full.png").write_bytes(base64.b64decode(full["data"]))
    print(f"screenshots: {shot} and {SCREENSHOTS / f'site-page-{label}-full.png'}")
    assert shot.read_bytes()[:8] == PNG
    assert browser.execute_script("return window.innerWidth;") == width
    assert browser.execute_script(READABILITY_JS) == []
