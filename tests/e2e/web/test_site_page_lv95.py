"""The site page and the downloads on a site in CH1903+ / LV95 (EPSG:2056, origin
2 683 100 / 1 247 200, 0.2 m cells): the axes' labels plus the offset their title states are
the site coordinates under them, no label is clipped, the y title clears the ticks, and the
page shows the CRS; the OBJ and STL downloads put every vertex on its cell within 1 mm."""

from __future__ import annotations

import io
import json
import re
import uuid

import httpx
import numpy as np
import pytest

from embank.clients.design_client import DesignClient
from embank.design.synthetic import s_curve_line, s_curve_spec_doc, sloping_site
from embank.terrain.frame import MapFrame
from tests.e2e.web.page_helpers import hover, open_page, wait_for_revision
from tests.e2e.web.test_site_page import leave_page  # noqa: F401 (autouse: leaves the page)
from tests.support import polling

pytestmark = [pytest.mark.browser, pytest.mark.xdist_group("site-page-lv95")]  # one lv95_site

ORIGIN_M = (2_683_100.0, 1_247_200.0)
OFFSET_TITLE = re.compile(r"^(E|N) \u2212 (\d{1,3}(?: \d{3})*) \[m\]$")
MM = 1e-3


@pytest.fixture(scope="module")
def lv95_site(open_service):
    """(name, design id, frame, heights): the S-curve case moved onto LV95, at revision 1."""
    local = sloping_site(resolution_m=0.2)
    f = local.frame
    frame = MapFrame(*ORIGIN_M, f.resolution_m, f.rows, f.cols, crs="EPSG:2056")
    name = f"lv95-{uuid.uuid4().hex[:6]}"
    z = np.asarray(local.z_m)
    with DesignClient(open_service) as client:
        client.create_site(name, frame)
        client.upload_survey(name, z, source="drone")
        spec = s_curve_spec_doc(s_curve_line() + np.asarray(ORIGIN_M))
        design = client.create_design(name, spec, name="s-curve")
        if not polling.wait_until(
            lambda: client.design(name, design.id).latest_revision == 1, deadline_s=120
        ):
            pytest.fail("the design on the LV95 site made no revision 1")
    return name, design.id, frame, z


def _axes(browser, canvas_id: str) -> dict:
    return json.loads(
        browser.execute_script(
            "return document.getElementById(arguments[0]).dataset.axes;", canvas_id
        )
    )


def _offset_of(title: str, axis: str) -> float:
    match = OFFSET_TITLE.match(title)
    assert match is not None and match.group(1) == axis, title
    return float(match.group(2).replace(" ", ""))


def test_the_axes_label_lv95_coordinates_with_the_offset_their_title_states(
    open_service, browser, lv95_site
):
    name, _, frame, _ = lv95_site
    open_page(browser, f"{open_service}/?site={name}")
    wait_for_revision(browser, 1)
    canvas = browser.find_element("id", "desired-map")
    width, height = canvas.size["width"], canvas.size["height"]
    axes = _axes(browser, "desired-map")
    x_offset, y_offset = _offset_of(axes["x"]["title"], "E"), _offset_of(axes["y"]["title"], "N")
    assert (x_offset, y_offset) == (2_683_000.0, 1_247_000.0)
    assert (axes["x"]["offset_m"], axes["y"]["offset_m"]) == (x_offset, y_offset)
    for axis, offset in (("x", x_offset), ("y", y_offset)):
        ticks = axes[axis]["ticks"]
        assert len(ticks) >= 3, axes[axis]
        for tick in ticks:  # the text written, plus the stated offset, is the tick's value
            assert float(tick["text"]) + offset == pytest.approx(tick["value"], abs=1e-9)
            assert tick["left_px"] >= 0 and tick["right_px"] <= width, tick  # nothing clipped
    x_ticks, y_ticks = axes["x"]["ticks"], axes["y"]["ticks"]
    for a, b in zip(x_ticks, x_ticks[1:], strict=False):
        assert a["right_px"] < b["left_px"], (a, b)  # x labels side by side
    title_left, title_right = axes["y"]["title_box_px"]
    assert title_left >= 0 and title_right < min(t["left_px"] for t in y_ticks)
    # under each label lies the site cell whose centre is that coordinate (half a cell, plus
    # a pixel for the pointer's rounding): the page's hover names the cell, the frame its centre
    m_per_px = (x_ticks[-1]["value"] - x_ticks[0]["value"]) / (
        x_ticks[-1]["at_px"] - x_ticks[0]["at_px"]
    )
    readout = browser.find_element("id", "hover")
    tolerance_m = frame.resolution_m / 2 + m_per_px
    inside_x = [t for t in x_ticks if ORIGIN_M[0] < t["value"] < ORIGIN_M[0] + 36]
    inside_y = [t for t in y_ticks if ORIGIN_M[1] < t["value"] < ORIGIN_M[1] + 20]
    assert inside_x and inside_y
    middle_y = frame.origin_y_m + frame.rows * frame.resolution_m / 2
    middle_x = frame.origin_x_m + frame.cols * frame.resolution_m / 2
    for tick in inside_x:
        y_px = y_ticks[0]["at_px"] + (y_ticks[0]["value"] - middle_y) / m_per_px
        hover(browser, canvas, round(tick["at_px"] - width / 2), round(y_px - height / 2))
        col = int(readout.get_attribute("data-col"))
        centre = frame.origin_x_m + (col + 0.5) * frame.resolution_m
        assert abs(float(tick["text"]) + x_offset - centre) <= tolerance_m, (tick, col)
    for tick in inside_y:
        x_px = x_ticks[0]["at_px"] + (middle_x - x_ticks[0]["value"]) / m_per_px
        hover(browser, canvas, round(x_px - width / 2), round(tick["at_px"] - height / 2))
        row = int(readout.get_attribute("data-row"))
        centre = frame.origin_y_m + (row + 0.5) * frame.resolution_m
        assert abs(float(tick["text"]) + y_offset - centre) <= tolerance_m, (tick, row)


def test_the_page_shows_the_crs_and_a_readout_in_crs_coordinates(open_service, browser, lv95_site):
    name, _, frame, _ = lv95_site
    open_page(browser, f"{open_service}/?site={name}")
    wait_for_revision(browser, 1)
    note = browser.find_element("id", "map-crs")
    assert note.get_attribute("data-crs") == "EPSG:2056"
    assert "EPSG:2056" in note.text
    hover(browser, browser.find_element("id", "current-map"), 20, -10)
    readout = browser.find_element("id", "hover")
    row, col = int(readout.get_attribute("data-row")), int(readout.get_attribute("data-col"))
    match = re.match(
        r"^E (\d{7}\.\d{2}) m, N (\d{7}\.\d{2}) m \(row (\d+), col (\d+)\)", readout.text
    )
    assert match is not None, readout.text
    east, north = float(match.group(1)), float(match.group(2))
    assert (int(match.group(3)), int(match.group(4))) == (row, col)
    res = frame.resolution_m
    assert frame.origin_x_m + col * res <= east <= frame.origin_x_m + (col + 1) * res
    assert frame.origin_y_m + row * res <= north <= frame.origin_y_m + (row + 1) * res


def _cells_within_a_mm(vertices_m: np.ndarray, frame: MapFrame) -> tuple[np.ndarray, np.ndarray]:
    """(row, col) of each vertex, asserting it sits within 1 mm of that cell's centre."""
    res = frame.resolution_m
    col = np.floor((vertices_m[:, 0] - frame.origin_x_m) / res).astype(int)
    row = np.floor((vertices_m[:, 1] - frame.origin_y_m) / res).astype(int)
    np.testing.assert_allclose(vertices_m[:, 0], frame.origin_x_m + (col + 0.5) * res, atol=MM)
    np.testing.assert_allclose(vertices_m[:, 1], frame.origin_y_m + (row + 0.5) * res, atol=MM)
    return row, col


def test_the_obj_and_stl_downloads_place_the_design_on_lv95_within_a_millimetre(
    open_service, lv95_site
):
    import trimesh

    name, design_id, frame, _ = lv95_site
    base = f"{open_service}/v1/sites/{name}/designs/{design_id}/revisions/1/desired"
    desired = np.load(io.BytesIO(httpx.get(base, params={"format": "npy"}, timeout=60).content))
    obj = httpx.get(base, params={"format": "obj"}, timeout=60)
    mesh = trimesh.load(io.BytesIO(obj.content), file_type="obj", process=False)
    row, col = _cells_within_a_mm(np.asarray(mesh.vertices), frame)  # absolute coordinates
    np.testing.assert_allclose(mesh.vertices[:, 2], desired[row, col], atol=MM)
    stl = httpx.get(base, params={"format": "stl"}, timeout=60)
    stem = f"{name}-d{design_id}-r1-desired-E2683100-N1247200"
    assert stl.headers["content-disposition"] == f'attachment; filename="{stem}.stl"'
    sidecar = httpx.get(f"{base}/offset", params={"format": "stl"}, timeout=60).json()
    assert sidecar["offset_m"] == [*ORIGIN_M, 0.0] and sidecar["file"] == f"{stem}.stl"
    assert sidecar["crs"] == "EPSG:2056"
    mesh = trimesh.load(io.BytesIO(stl.content), file_type="stl", process=False)
    site = np.unique(np.asarray(mesh.vertices, dtype=np.float64), axis=0) + sidecar["offset_m"]
    row, col = _cells_within_a_mm(site, frame)
    np.testing.assert_allclose(site[:, 2], desired[row, col], atol=MM)


def test_the_landxml_and_3dm_downloads_name_the_revision_and_carry_the_ground(
    open_service, lv95_site
):
    import rhino3dm

    from tests.support import export_readers

    name, design_id, frame, survey = lv95_site
    base = f"{open_service}/v1/sites/{name}/designs/{design_id}/revisions/1/desired"
    desired = np.load(io.BytesIO(httpx.get(base, params={"format": "npy"}, timeout=60).content))
    data = httpx.get(base, params={"format": "landxml"}, timeout=60).content
    doc = export_readers.landxml_valid(data)
    ns = export_readers.LANDXML_NS
    label = f"{name}-d{design_id}-r1"
    surfaces = doc.findall("l:Surfaces/l:Surface", ns)
    assert [s.get("name") for s in surfaces] == [label, f"{label}-existing"]
    for surface, heights in zip(surfaces, (desired, survey), strict=True):
        points = surface.findall("l:Definition/l:Pnts/l:P", ns)
        xyz = np.array([[float(v) for v in p.text.split()] for p in points])[:, [1, 0, 2]]
        row, col = _cells_within_a_mm(xyz, frame)
        np.testing.assert_allclose(xyz[:, 2], heights[row, col], atol=MM)
    (alignment,) = doc.findall("l:Alignments/l:Alignment", ns)
    assert alignment.get("name") == f"{label}-design-line"
    model = rhino3dm.File3dm.FromByteArray(
        httpx.get(base, params={"format": "3dm"}, timeout=60).content
    )
    assert model.ArchiveVersion == 70
    anchor = model.Settings.EarthAnchorPoint
    base_point = anchor.ModelBasePoint
    from pyproj import Transformer

    at_origin = [*ORIGIN_M, 0.0]
    assert at_origin == [base_point.X, base_point.Y, base_point.Z]
    assert anchor.Name == "CH1903+ / LV95"
    to_wgs84 = Transformer.from_crs("EPSG:2056", "EPSG:4326", always_xy=True)
    longitude, latitude = to_wgs84.transform(*ORIGIN_M)
    assert (anchor.EarthBasepointLatitude, anchor.EarthBasepointLongitude) == (latitude, longitude)
    assert {o.Attributes.Name for o in model.Objects} >= {
        f"{label}-outside",
        f"{label}-design_line",
    }


def test_the_ply_download_holds_absolute_doubles_when_asked_and_stl_refuses(
    open_service, lv95_site
):
    import trimesh

    name, design_id, frame, _ = lv95_site
    base = f"{open_service}/v1/sites/{name}/designs/{design_id}/revisions/1/desired"
    ply = httpx.get(base, params={"format": "ply", "coordinates": "absolute"}, timeout=60)
    assert b"property double x" in ply.content[:1024]
    mesh = trimesh.load(io.BytesIO(ply.content), file_type="ply", process=False)
    _cells_within_a_mm(np.asarray(mesh.vertices), frame)
    refused = httpx.get(base, params={"format": "stl", "coordinates": "absolute"}, timeout=60)
    assert refused.status_code == 400
    assert refused.headers["content-type"].startswith("application/problem+json")
    assert "stl holds float32 vertices" in refused.json()["detail"]
