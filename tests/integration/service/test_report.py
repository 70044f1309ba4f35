"""GET .../revisions/{n}/report with the real design package in process: the PDF's text read
back with pypdf and the HTML page parsed give the same rows, and their figures equal the
API's (the revision's volumes and errors by part, its checks, the machine's poses) and
volumes computed here with numpy from the API's maps; the site's timeline holds the machine's survey and the checks."""

from __future__ import annotations

import base64
import io
import re
import time
from datetime import datetime
from html.parser import HTMLParser

import numpy as np
import pytest
from svc_helpers import start_server
from test_checks_route import checked_summary

from embank.terrain.elevation_map import ElevationMap
from embank.terrain.frame import MapFrame
from tests.support.swale_specs import swale_spec

pypdf = pytest.importorskip("pypdf")

RES_M, ROWS, COLS = 0.2, 50, 100  # 20 m x 10 m
X0, Y0 = 2683100.0, 1247200.0
FRAME = {"origin_x_m": X0, "origin_y_m": Y0, "resolution_m": RES_M, "rows": ROWS, "cols": COLS}
SPEC = swale_spec([[X0 + 3.0, Y0 + 4.0], [X0 + 19.95, Y0 + 4.0]])
DUG = (slice(15, 22), slice(30, 60))  # where the machine has dug 0.1 m by the second survey
SITE = "report-plane"


def _npy(z: np.ndarray) -> bytes:
    out = io.BytesIO()
    np.save(out, z.astype(np.float32))
    return out.getvalue()


def _plane() -> np.ndarray:
    x = (np.arange(COLS) + 0.5) * RES_M
    return np.tile(100.0 - 0.02 * x, (ROWS, 1))


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    url = f"sqlite:///{tmp_path_factory.mktemp('report') / 'report.db'}"
    running = start_server(
        url,
        design_engine="embank.service.pipeline.engine:DesignPackageEngine",
        machine_pose_hz=1000.0,
    )
    yield running
    running.stop()


@pytest.fixture(scope="module")
def built(served):
    """The plane (EPSG:2056), its design (revision 1), a machine with poses, a second survey
    with a dug patch (revision 2), both revisions' checks done."""
    with served.client(served.admin_token) as c:
        r = c.post("/v1/sites", json={"name": SITE, "frame": {**FRAME, "crs": "EPSG:2056"}})
        assert r.status_code == 201, r.text
        surveys = "/v1/sites/" + SITE + "/surveys"
        c.post(surveys, content=_npy(_plane()), params={"format": "npy"}).raise_for_status()
        r = c.post(f"/v1/sites/{SITE}/designs", json={"name": "straight", "spec": SPEC})
        assert r.status_code == 201, r.text
        design = r.json()["id"]
        base = f"/v1/sites/{SITE}/designs/{design}"
        checked_summary(c, f"{base}/revisions", 1)
        machine = {"name": "heap1", "ros_namespace": "/heap1", "design_id": design}
        assert c.post(f"/v1/sites/{SITE}/machines", json=machine).status_code == 201
        for i in range(4):
            pose = {"x_m": X0 + 5.0 + i, "y_m": Y0 + 3.0, "heading_rad": 0.0}
            r = c.post(f"/v1/sites/{SITE}/machines/heap1/poses", json=pose)
            assert r.status_code == 201, r.text
        dug = _plane()
        dug[DUG] -= 0.1
        _from_machine(served, "heap1", dug)
        for _ in range(600):
            if c.get(base).json()["latest_revision"] == 2:
                break
            time.sleep(0.05)
        summary = checked_summary(c, f"{base}/revisions", 2)
        assert summary["checks"]["state"] == "done", summary
        viewer = c.post("/v1/tokens", json={"role": "viewer", "sites": [SITE]}).json()["token"]
    return {"design": design, "base": base, "viewer": viewer}


def _from_machine(served, name: str, z: np.ndarray) -> None:
    """z as the machine's map over ROS: the one way in for them (service.ros.links)."""
    from embank.service.ros import machines
    from embank.service.ros.links import survey_submitter
    from embank.service.storage import store

    ctx = served.app.state.ctx
    with ctx.db.read() as session:
        machine_id = machines.get_machine(session, store.get_site(session, SITE), name).id
    frame = MapFrame(**FRAME, crs="EPSG:2056")
    survey_submitter(ctx, SITE, machine_id=machine_id)(ElevationMap(frame, z.astype(np.float32)))


@pytest.fixture(scope="module")
def viewer(served, built):
    with served.client(built["viewer"]) as c:
        yield c


@pytest.fixture(scope="module")
def pdf(viewer, built):
    r = viewer.get(f"{built['base']}/revisions/2/report", params={"format": "pdf"})
    assert r.status_code == 200, r.text
    assert r.headers["content-type"] == "application/pdf"
    name = f'attachment; filename="{SITE}-d{built["design"]}-r2-report.pdf"'
    assert r.headers["content-disposition"] == name
    return pypdf.PdfReader(io.BytesIO(r.content))


def _pdf_rows(reader) -> dict[str, str]:
    """'label: value' lines of the text pages (all but the maps and the section), as
    {label: value}."""
    rows = {}
    for page in reader.pages[:-2]:
        for line in page.extract_text().splitlines():
            label, sep, value = line.partition(": ")
            if sep:
                rows[label.strip()] = value.strip()
    return rows


class _Page(HTMLParser):
    """The rows (th, td) and the image sources of the report page."""

    def __init__(self) -> None:
        super().__init__()
        self.rows: dict[str, str] = {}
        self.images: list[str] = []
        self.links: list[str] = []
        self._cell: str | None = None
        self._label = ""
        self._text: list[str] = []

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        if tag in ("th", "td"):
            self._cell, self._text = tag, []
        if tag == "img":
            self.images.append(attrs["src"])
        for key in ("href", "src"):
            if key in attrs and tag != "img":
                self.links.append(attrs[key])

    def handle_data(self, data):
        if self._cell:
            self._text.append(data)

    def handle_endtag(self, tag):
        if tag == "th" and self._cell == "th":
            self._label = "".join(self._text).strip()
        if tag == "td" and self._cell == "td":
            self.rows[self._label] = "".join(self._text).strip()
        if tag in ("th", "td"):
            self._cell = None


def _numbers(text: str) -> list[float]:
    return [float(v) for v in re.findall(r"-?\d+(?:\.\d+)?", text)]


def _volumes(text: str) -> tuple[float, float, float, int]:
    m = re.fullmatch(r"cut (-?[\d.]+), fill (-?[\d.]+), net (-?[\d.]+) \((\d+) cells\)", text)
    assert m, text
    return float(m[1]), float(m[2]), float(m[3]), int(m[4])


def _printed(value: float, digits: int) -> float:
    return float(f"{value:.{digits}f}")


def _npy_of(viewer, path: str) -> np.ndarray:
    r = viewer.get(path, params={"format": "npy"})
    assert r.status_code == 200, r.text
    return np.load(io.BytesIO(r.content))


def test_the_pdf_volumes_equal_the_revisions_and_numpys(viewer, built, pdf):
    rows = _pdf_rows(pdf)
    revision = viewer.get(f"{built['base']}/revisions/2").json()
    volumes = revision["volumes"]
    cut, fill, _, _ = _volumes(rows["designed (desired vs first survey, footprint)"])
    assert (cut, fill) == (_printed(volumes["cut_m3"], 2), _printed(volumes["fill_m3"], 2))
    cut, fill, _, cells = _volumes(rows["moved (current vs first survey)"])
    assert cut == _printed(volumes["cut_so_far_m3"], 2) > 0
    assert fill == _printed(volumes["fill_so_far_m3"], 2)
    assert cells == ROWS * COLS
    # still to move, with numpy on the API's maps: the desired surface, the parts and the
    # site's state after the second survey (the one revision 2 was made on)
    desired = _npy_of(viewer, f"{built['base']}/revisions/2/desired").astype(np.float64)
    part = _npy_of(viewer, f"{built['base']}/revisions/2/parts")
    current = _npy_of(viewer, f"/v1/sites/{SITE}/state").astype(np.float64)
    dz = np.where(part != 0, desired - current, 0.0)
    cell_m2 = RES_M * RES_M
    cut_here, fill_here = -dz[dz < 0].sum() * cell_m2, dz[dz > 0].sum() * cell_m2
    cut, fill, net, cells = _volumes(rows["still to move (desired vs current, footprint)"])
    assert (cut, fill) == (_printed(cut_here, 2), _printed(fill_here, 2))
    assert net == _printed(fill_here - cut_here, 2) and cells == int((part != 0).sum())
    share = rows["share moved toward the design"]
    assert share == f"{100 * revision['moved_share']:.1f} %"


def test_the_pdf_errors_checks_and_dates_equal_the_apis(viewer, built, pdf):
    rows = _pdf_rows(pdf)
    revision = viewer.get(f"{built['base']}/revisions/2").json()
    by_part = revision["mean_error_by_part_m"]
    names = {
        "swale": "swale",
        "front_face": "front face",
        "crest": "crest",
        "back_face": "back face",
    }
    for key, name in names.items():
        expected = f"{by_part[key]:.3f}" if key in by_part else "no known cell"
        assert rows[f"mean |error| {name}"] == expected
    assert rows["mean |error| (swale and front face)"] == f"{revision['mean_error_m']:.3f}"
    assert rows["95 % of |error| within"] == f"{revision['p95_abs_error_m']:.3f}"
    checks = revision["checks"]
    said = {True: "yes", False: "no", None: "n/a"}
    assert rows["state"] == "done"
    assert rows["swale drains"] == said[checks["drains"]]
    assert rows["swale carries the design storm"] == said[checks["carries_design_storm"]]
    assert int(rows["ponds on the design"]) == checks["ponds"]
    assert int(rows["flat swale stretches"]) == checks["flat_stretches"]
    assert int(rows["faces flagged (factor of safety)"]) == checks["faces_flagged"]
    assert int(rows["ponds on the built surface"]) == checks["built_ponds"]
    assert rows["CRS"] == "EPSG:2056" and rows["site"] == SITE
    made = datetime.fromisoformat(revision["created_at"])
    assert rows["revision made"] == made.strftime("%Y-%m-%d %H:%M:%S UTC")
    assert rows["revision"] == "2, after a new survey"
    assert len(pdf.pages) == 3  # the text, the maps, the section
    maps_text = pdf.pages[1].extract_text()
    assert "N" in maps_text.split() and re.search(r"\b\d+ m\b", maps_text)  # north, scale


def test_the_machine_hours_are_the_poses_gaps(viewer, built, pdf):
    rows = _pdf_rows(pdf)
    revision = viewer.get(f"{built['base']}/revisions/2").json()
    made = datetime.fromisoformat(revision["created_at"])
    poses = viewer.get(f"/v1/sites/{SITE}/machines/heap1/poses").json()
    times = sorted(datetime.fromisoformat(p["created_at"]) for p in poses)
    times = [t for t in times if t <= made]
    gaps = [(b - a).total_seconds() for a, b in zip(times, times[1:], strict=False)]
    seconds = sum(g for g in gaps if g <= 300.0)
    hours, _, _ = rows["machine heap1"].partition(" h ")
    assert float(hours) == _printed(seconds / 3600, 2)
    assert f"({seconds:.0f} s) from {len(times)} poses" in rows["machine heap1"]


def test_the_html_page_holds_the_pdfs_rows_and_embeds_its_pictures(viewer, built, pdf):
    r = viewer.get(f"{built['base']}/revisions/2/report", headers={"Accept": "text/html"})
    assert r.status_code == 200, r.text
    assert r.headers["content-type"].startswith("text/html")
    assert r.headers["content-disposition"].endswith(f'-d{built["design"]}-r2-report.html"')
    page = _Page()
    page.feed(r.text)
    assert page.rows == _pdf_rows(pdf)
    assert len(page.images) == 5 and page.links == []  # four maps and the section, inline
    for src in page.images:
        head, _, data = src.partition(",")
        assert head == "data:image/png;base64"
        assert base64.b64decode(data)[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_timeline_holds_the_machines_survey_and_the_finished_checks(viewer, built):
    surveys = viewer.get(f"/v1/sites/{SITE}/timeline", params={"source": "machine"}).json()
    [survey] = [e for e in surveys["entries"] if e["kind"] == "survey"]
    assert (survey["survey"], survey["source"], survey["machine"]) == (2, "machine", "heap1")
    assert survey["sentence"] == "survey 2 from machine heap1 stored, 100 % of the site"
    r = viewer.get(f"/v1/sites/{SITE}/timeline", params={"kind": "checks"})
    entries = r.json()["entries"]
    assert [(e["revision"], e["state"]) for e in entries] == [(1, "done"), (2, "done")]
    assert entries[0]["sentence"] == f"checks of design {built['design']} revision 1 done"
    assert entries[1]["href"] == f"{built['base']}/revisions/2/checks"


@pytest.mark.parametrize(
    ("path", "params", "status"),
    [
        ("/revisions/9/report", {}, 404),
        ("/revisions/0/report", {}, 422),
        ("/revisions/2/report", {"format": "docx"}, 422),
    ],
)
def test_bad_report_requests_are_problems(viewer, built, path, params, status):
    r = viewer.get(built["base"] + path, params=params)
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith("application/problem+json")
    other = viewer.get(f"/v1/sites/{SITE}/designs/987654/revisions/1/report")
    assert other.status_code == 404
    refused = viewer.get(f"{built['base']}/revisions/2/report", headers={"Accept": "image/png"})
    assert refused.status_code == 406


def test_a_report_of_the_first_revision_by_an_engine_without_pictures_says_what_it_lacks(
    server, site_name
):
    """The stand-in engine draws no section and makes no checks; revision 1 moved nothing."""
    from svc_helpers import PAD, make_site, ramp_map, upload, wait_revision

    with server.client(server.admin_token) as c:
        make_site(c, site_name)
        assert upload(c, site_name, ramp_map()).status_code == 201
        r = c.post(f"/v1/sites/{site_name}/designs", json={"name": "pad", "spec": {"pad": PAD}})
        design = r.json()["id"]
        wait_revision(c, site_name, design, 1)
        base = f"/v1/sites/{site_name}/designs/{design}/revisions/1/report"
        page = _Page()
        page.feed(c.get(base, params={"format": "html"}).text)
        reader = pypdf.PdfReader(io.BytesIO(c.get(base).content))
    assert _pdf_rows(reader) == page.rows
    assert (
        page.rows["moved (current vs first survey)"] == "cut 0.00, fill 0.00, net 0.00 (20 cells)"
    )
    assert page.rows["state"] == "not made for this revision"
    assert page.rows["machines"] == "none builds this design"
    assert page.rows["CRS"] == "none (local metres)"
    assert len(page.images) == 4  # the maps; no section
    assert "the section is not available" in reader.pages[-1].extract_text()
