"""GET /v1/sites/{site}/timeline: a site's surveys (drone, upload, machine), revisions of two
designs and a spec change, in the order they happened, filtered, paged and as CSV read back,
with the stand-in engine in process."""

from __future__ import annotations

import csv
import io
import uuid
from datetime import datetime, timedelta

import pytest
from svc_helpers import PAD, make_site, ramp_map, upload, wait_revision


def _survey(c, site: str, offset_m: float, source: str) -> int:
    r = upload(c, site, ramp_map(offset_m=offset_m), source=source)
    assert r.status_code == 201, r.text
    return r.json()["id"]


def _design(c, site: str, name: str) -> int:
    r = c.post(f"/v1/sites/{site}/designs", json={"name": name, "spec": {"pad": PAD}})
    assert r.status_code == 201, r.text
    return r.json()["id"]


@pytest.fixture(scope="module")
def built(server):
    """Three surveys (drone, upload, excavator), two designs, a spec change of the first."""
    site = f"tl-{uuid.uuid4().hex[:8]}"
    with server.client(server.admin_token) as c:
        make_site(c, site)
        drone = _survey(c, site, 0.0, "drone")
        first = _design(c, site, "first")
        wait_revision(c, site, first, 1)
        manual = _survey(c, site, 1.0, "manual")
        wait_revision(c, site, first, 2)
        second = _design(c, site, "second")
        wait_revision(c, site, second, 1)
        machine = _survey(c, site, 2.0, "excavator")
        wait_revision(c, site, first, 3)
        wait_revision(c, site, second, 2)
        r = c.patch(
            f"/v1/sites/{site}/designs/{first}", json={"spec": {"pad": PAD, "swell_factor": 1.1}}
        )
        assert r.status_code == 200, r.text
        wait_revision(c, site, first, 4)
        viewer = c.post("/v1/tokens", json={"role": "viewer", "sites": [site]}).json()["token"]
    return {
        "site": site,
        "surveys": {"drone": drone, "upload": manual, "machine": machine},
        "designs": (first, second),
        "viewer": viewer,
    }


@pytest.fixture()
def viewer(server, built):
    with server.client(built["viewer"]) as c:
        yield c


def _timeline(c, site: str, **params) -> dict:
    r = c.get(f"/v1/sites/{site}/timeline", params=params)
    assert r.status_code == 200, r.text
    return r.json()


def _key(entry: dict) -> tuple:
    return (entry["kind"], entry["source"], entry["design"], entry["revision"], entry["survey"])


def test_the_timeline_holds_each_survey_revision_and_spec_change_in_order(viewer, built):
    site, surveys, (first, second) = built["site"], built["surveys"], built["designs"]
    body = _timeline(viewer, site)
    entries = body["entries"]
    assert body["site"] == site and body["time_zone"] is None and body["next_after"] is None
    ids = [e["event_id"] for e in entries]
    assert ids == sorted(ids) and len(set(ids)) == len(ids)
    moments = [datetime.fromisoformat(e["at"]) for e in entries]
    assert all(m.utcoffset() == timedelta(0) for m in moments)
    assert moments == sorted(moments)
    d, u, m = surveys["drone"], surveys["upload"], surveys["machine"]
    keys = [_key(e) for e in entries]
    # revisions 3 and 2 of the two designs follow the machine's survey in either order
    assert keys[:6] == [
        ("survey", "drone", None, None, d),
        ("revision", None, first, 1, d),
        ("survey", "upload", None, None, u),
        ("revision", None, first, 2, u),
        ("revision", None, second, 1, u),
        ("survey", "machine", None, None, m),
    ]
    assert set(keys[6:8]) == {("revision", None, first, 3, m), ("revision", None, second, 2, m)}
    assert sorted(keys[8:], key=str) == [
        ("revision", None, first, 4, m),
        ("spec", None, first, None, None),
    ]
    by_key = {_key(e): e for e in entries}
    assert by_key[keys[0]]["sentence"] == f"survey {d} from drone stored, 100 % of the site"
    assert by_key[keys[0]]["href"] == f"/v1/sites/{site}/surveys/{d}"
    assert datetime.fromisoformat(by_key[keys[0]]["taken_at"]).utcoffset() == timedelta(0)
    assert by_key[keys[1]]["sentence"] == (
        f"revision 1 of design {first} from survey {d} after a new design, balanced"
    )
    spec = by_key[("spec", None, first, None, None)]
    assert spec["sentence"] == f"spec of design {first} changed: swell_factor"
    spec_revision = by_key[("revision", None, first, 4, m)]
    assert spec_revision["sentence"].endswith("after a spec change, balanced")
    assert viewer.get(spec_revision["href"]).json()["cause"] == "spec"


def test_filters_by_source_by_design_and_by_kind(viewer, built):
    site, surveys, (first, second) = built["site"], built["surveys"], built["designs"]
    whole = _timeline(viewer, site)["entries"]
    drone = _timeline(viewer, site, source="drone")["entries"]
    assert drone == [e for e in whole if e["kind"] != "survey" or e["source"] == "drone"]
    machine = _timeline(viewer, site, source="machine", kind="survey")["entries"]
    assert [(e["survey"], e["source"], e["machine"]) for e in machine] == [
        (surveys["machine"], "machine", None)  # sent over HTTP: no machine named it
    ]
    two = _timeline(viewer, site, source=["drone", "upload"], kind="survey")["entries"]
    assert [e["survey"] for e in two] == [surveys["drone"], surveys["upload"]]
    of_second = _timeline(viewer, site, design=second)["entries"]
    assert of_second == [e for e in whole if e["design"] in (None, second)]
    assert [e["revision"] for e in of_second if e["kind"] == "revision"] == [1, 2]
    revisions = _timeline(viewer, site, design=first, kind=["revision", "spec"])["entries"]
    assert {e["kind"] for e in revisions} == {"revision", "spec"}
    assert all(e["design"] == first for e in revisions)


def test_pages_join_into_the_whole_timeline(viewer, built):
    site = built["site"]
    whole = _timeline(viewer, site)["entries"]
    pages, after = [], 0
    while True:
        r = viewer.get(f"/v1/sites/{site}/timeline", params={"limit": 3, "after": after})
        body = r.json()
        pages += body["entries"]
        if body["next_after"] is None:
            assert "link" not in r.headers
            break
        assert f"after={body['next_after']}" in r.headers["link"]
        assert r.headers["link"].endswith('>; rel="next"')
        after = body["next_after"]
    assert pages == whole


def test_the_csv_reads_back_as_the_json_entries(viewer, built):
    site = built["site"]
    first = built["designs"][0]
    r = viewer.get(f"/v1/sites/{site}/timeline", params={"format": "csv", "design": first})
    assert r.status_code == 200, r.text
    assert r.headers["content-type"].startswith("text/csv")
    assert r.headers["content-disposition"] == f'attachment; filename="{site}-timeline.csv"'
    rows = list(csv.DictReader(io.StringIO(r.text)))
    entries = _timeline(viewer, site, design=first)["entries"]
    assert len(rows) == len(entries) > 0
    for row, entry in zip(rows, entries, strict=True):
        assert row == {k: "" if v is None else str(v) for k, v in entry.items()}
        assert datetime.fromisoformat(row["at"]) == datetime.fromisoformat(entry["at"])
    accepted = viewer.get(f"/v1/sites/{site}/timeline", headers={"Accept": "text/csv"})
    assert accepted.headers["content-type"].startswith("text/csv")


@pytest.mark.parametrize(
    ("params", "status"),
    [
        ({"source": "satellite"}, 422),
        ({"kind": "pose"}, 422),
        ({"design": 0}, 422),
        ({"design": 2**40}, 404),
        ({"limit": 0}, 422),
        ({"format": "xml"}, 422),
    ],
)
def test_bad_filters_are_problems(viewer, built, params, status):
    r = viewer.get(f"/v1/sites/{built['site']}/timeline", params=params)
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith("application/problem+json")


def test_an_unknown_site_is_not_found_and_another_sites_viewer_is_forbidden(server, built):
    with server.client(server.admin_token) as c:
        assert c.get("/v1/sites/no-such-site/timeline").status_code == 404
        other = c.post("/v1/tokens", json={"role": "viewer", "sites": ["elsewhere"]}).json()
    with server.client(other["token"]) as c:
        assert c.get(f"/v1/sites/{built['site']}/timeline").status_code == 403
