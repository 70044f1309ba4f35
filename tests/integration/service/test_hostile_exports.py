"""Exports made once and streamed from the cache, bounded per role and format; upload limits
per role; the decode deadline; the start-up sweep of partial export files."""

from __future__ import annotations

import httpx
import pytest
from svc_helpers import PAD, make_site, ramp_map, start_server, upload
from svc_standin_engine import ExportingStandinEngine

from embank.terrain.io.las import write_las


@pytest.fixture()
def exports_server(tmp_path, sqlite_url):
    cache = tmp_path / "exports"
    cache.mkdir()
    (cache / "abc.landxml.999.dead.part").write_bytes(b"half an export")
    running = start_server(
        sqlite_url,
        decode_workers=True,
        design_engine="svc_standin_engine:ExportingStandinEngine",
        export_cache_dir=str(cache),
        export_max_cells={"viewer": 10, "designer": 100, "designer:stl": 10},
        role_max_points={"excavator": 3},
    )
    running.cache = cache
    yield running
    running.stop()


def _as(server, admin, role: str, sites: list[str]) -> httpx.Client:
    token = admin.post("/v1/tokens", json={"role": role, "sites": sites}).json()["token"]
    return server.client(token)


def _design(admin, site: str) -> str:
    make_site(admin, site)
    assert upload(admin, site, ramp_map()).status_code == 201
    r = admin.post(f"/v1/sites/{site}/designs", json={"name": "pad", "spec": {"pad": PAD}})
    assert r.status_code == 201, r.text
    return f"/v1/sites/{site}/designs/{r.json()['id']}/revisions/1/desired"


def test_partial_export_files_are_swept_at_start_up(exports_server):
    assert list(exports_server.cache.glob("*.part")) == []


def test_mesh_exports_are_bounded_per_role_and_format(exports_server, site_name):
    with exports_server.client(exports_server.admin_token) as admin:
        desired = _design(admin, site_name)
        with _as(exports_server, admin, "viewer", [site_name]) as viewer:
            r = viewer.get(desired, params={"format": "obj"})
            assert r.status_code == 413
            assert r.json()["detail"] == (
                "a obj export of 20 cells is over the limit of 10 cells for role 'viewer' "
                "(export_max_cells); the map itself is offered as format=tif or npy"
            )
            assert viewer.get(desired, params={"format": "tif"}).status_code == 200
        with _as(exports_server, admin, "designer", [site_name]) as designer:
            assert designer.get(desired, params={"format": "obj"}).status_code == 200
            r = designer.get(desired, params={"format": "stl"})
            assert r.status_code == 413 and "limit of 10 cells for role 'designer'" in r.text
        assert admin.get(desired, params={"format": "stl"}).status_code == 200  # no admin limit


def test_an_export_is_made_once_then_streamed_from_the_cache(exports_server, site_name):
    with exports_server.client(exports_server.admin_token) as admin:
        desired = _design(admin, site_name)
        made = ExportingStandinEngine.made
        first = admin.get(desired, params={"format": "landxml"})
        assert first.status_code == 200, first.text
        files = list(exports_server.cache.glob("*.landxml"))
        inode = [f.stat().st_ino for f in files]
        second = admin.get(desired, params={"format": "landxml"})
        assert second.content == first.content
        assert int(second.headers["content-length"]) == len(first.content)
        assert second.headers["etag"] == first.headers["etag"]
        assert ExportingStandinEngine.made == made + 1
        assert [f.stat().st_ino for f in exports_server.cache.glob("*.landxml")] == inode
        assert any(f.read_bytes() == first.content for f in files)


def test_upload_point_limits_are_per_role(exports_server, site_name, tmp_path):
    points = [[0.2, 0.2, 1.0], [0.4, 0.2, 1.0], [0.2, 0.4, 1.0], [0.4, 0.4, 1.0]]  # one cell
    data = write_las(tmp_path / "c.las", points).read_bytes()
    with exports_server.client(exports_server.admin_token) as admin:
        make_site(admin, site_name)
        assert upload(admin, site_name, ramp_map()).status_code == 201  # the reference
        with _as(exports_server, admin, "excavator", [site_name]) as digger:
            r = digger.post(
                f"/v1/sites/{site_name}/surveys", content=data, params={"format": "las"}
            )
            assert r.status_code == 422
            assert r.json()["detail"] == (
                "the las point cloud is not usable: the las upload claims 4 points, over the "
                "limit of 3 points"
            )
        r = admin.post(f"/v1/sites/{site_name}/surveys", content=data, params={"format": "las"})
        assert r.status_code == 201, r.text


def test_gridding_stops_at_the_decode_deadline(tmp_path, site_name):
    running = start_server(
        f"sqlite:///{tmp_path / 'deadline.db'}", decode_workers=True, decode_timeout_s=1e-9
    )
    points = [[x + 0.5, y + 0.5, 1.0] for x in range(5) for y in range(4)]
    data = write_las(tmp_path / "c.las", points).read_bytes()
    try:
        with running.client(running.admin_token) as admin:
            make_site(admin, site_name)
            r = admin.post(f"/v1/sites/{site_name}/surveys", content=data, params={"format": "las"})
            assert r.status_code == 422
            assert r.json()["detail"] == (
                "gridding the las upload took longer than the limit of 1e-09 s (decode_timeout_s)"
            )
            assert admin.get(f"/v1/sites/{site_name}/surveys").json() == []
    finally:
        running.stop()


# --- every format counted before it starts (service.http.export_budget) -------------------

MESH = ("landxml", "obj", "stl", "glb", "ply", "3dm", "compas")
BUDGET = {
    "export_max_cells": {"viewer": 10, "designer": 1000},
    "export_max_bytes": {"designer": 300},
    "export_memory_bytes": {"excavator": 1000},
    "preview_max_plan_pairs": 100,
}


@pytest.fixture(scope="module")
def budget_server(tmp_path_factory):
    """A stand-in engine with the real exports, on a 20-cell site with a design; a token of
    each role, their ids."""
    folder = tmp_path_factory.mktemp("budget")
    running = start_server(
        f"sqlite:///{folder / 'b.db'}",
        design_engine="svc_standin_engine:ExportingStandinEngine",
        **BUDGET,
    )
    with running.client(running.admin_token) as admin:
        desired = _design(admin, "budget")
        running.design = desired.split("/revisions/")[0]
        running.tokens = {}
        for role in ("viewer", "designer", "excavator"):
            made = admin.post("/v1/tokens", json={"role": role, "sites": ["budget"]}).json()
            running.tokens[role] = (made["id"], made["token"])
    yield running
    running.stop()


def _client(server, role: str) -> httpx.Client:
    return server.client(server.tokens[role][1])


def _preview(c: httpx.Client, server, fmt: str, spec: dict | None = None, **params):
    body = {"spec": spec} if spec else {}
    return c.post(f"{server.design}/preview", json=body, params={"format": fmt, **params})


def _problem(r: httpx.Response, status: int) -> str:
    assert r.status_code == status, r.text
    assert r.headers["content-type"] == "application/problem+json"
    return r.json()["detail"]


def test_every_mesh_format_of_a_preview_or_an_export_is_counted_for_a_viewer(budget_server):
    made = ExportingStandinEngine.made
    with _client(budget_server, "viewer") as viewer:
        for fmt in MESH:
            expected = (
                f"a {fmt} export of 20 cells is over the limit of 10 cells for role 'viewer' "
                "(export_max_cells); the map itself is offered as format=tif or npy"
            )
            assert _problem(_preview(viewer, budget_server, fmt), 413) == expected, fmt
            r = viewer.get(f"{budget_server.design}/revisions/1/desired", params={"format": fmt})
            assert _problem(r, 413) == expected, fmt
        assert _preview(viewer, budget_server, "stl", step=2).status_code == 200  # 6 cells
    assert ExportingStandinEngine.made == made + 1  # only the thinned one was made


def test_maps_are_bounded_by_their_output_bytes(budget_server):
    design = budget_server.design
    with _client(budget_server, "designer") as designer:
        for fmt, size in (("tif", "4,178"), ("json", "4,316")):
            expected = (
                f"a {fmt} export of 20 cells makes about {size} bytes, over the limit of 300 "
                "bytes for role 'designer' (export_max_bytes)"
            )
            assert _problem(_preview(designer, budget_server, fmt), 413) == expected
            r = designer.get(f"{design}/revisions/1/desired", params={"format": fmt})
            assert _problem(r, 413) == expected
        assert _preview(designer, budget_server, "npy").status_code == 200  # 208 bytes


def test_a_preview_counts_the_memory_of_its_design_compute(budget_server):
    with _client(budget_server, "excavator") as digger:
        assert _problem(_preview(digger, budget_server, "summary"), 413) == (
            "a preview summary of 20 cells needs about 8,000 bytes of memory, over the limit "
            "of 1,000 bytes for role 'excavator' (export_memory_bytes)"
        )


def test_a_mesh_plan_preview_is_bounded_by_its_cell_triangle_pairs(budget_server):
    # 101 triangles over the whole 5 x 4 m site: 20 cells in each bounding box
    plans = [{"vertices": [[0, 0, 1], [5, 0, 1], [0, 4, 1]], "faces": [[0, 1, 2]] * 101}]
    spec = {"pad": PAD, "kind": "mesh_plans", "plans": plans}
    with budget_server.client(budget_server.admin_token) as admin:
        assert _problem(_preview(admin, budget_server, "summary", spec), 413) == (
            "the mesh plans of this preview test 2,020 cell-triangle pairs, over the limit of "
            "100 (preview_max_plan_pairs); send fewer or smaller triangles"
        )


def test_hops_mesh_outputs_are_counted_with_their_step(budget_server):
    from embank.schemas.hops import solve_request

    inputs = {
        "token": ("Text", [budget_server.tokens["viewer"][1]]),
        "site": ("Text", ["budget"]),
        "design": ("Integer", [int(budget_server.design.rsplit("/", 1)[1])]),
    }
    with budget_server.client() as plain:
        body = solve_request("/hops/latest_revision", inputs | {"step": ("Integer", [1])})
        assert _problem(plain.post("/solve", json=body), 413) == (
            "a Hops mesh output of 20 cells is over the limit of 10 cells for role 'viewer' "
            "(export_max_cells); the map itself is offered as format=tif or npy"
        )
        body = solve_request("/hops/latest_revision", inputs | {"step": ("Integer", [2])})
        r = plain.post("/solve", json=body)  # 2 x 3 cells
        assert r.status_code == 200 and r.json().get("errors") is None, r.text


def test_a_token_over_its_previews_at_once_gets_429_and_all_over_theirs_503(budget_server):
    from embank.service.http.export_budget import export_cost
    from embank.terrain.frame import MapFrame

    ctx = budget_server.app.state.ctx
    viewer_id = budget_server.tokens["viewer"][0]
    cost = export_cost("npy", MapFrame(0.0, 0.0, 1.0, 1, 1))
    with _client(budget_server, "viewer") as viewer, _client(budget_server, "designer") as d:
        with ctx.budget.admit(ctx.settings, viewer_id, cost):
            with ctx.budget.admit(ctx.settings, viewer_id, cost):
                r = _preview(viewer, budget_server, "summary")
                assert _problem(r, 429) == (
                    "this token runs 2 previews or exports at once already (export_per_token); "
                    "send it again when one has answered"
                )
                assert r.headers["retry-after"] == "2"
                with (
                    ctx.budget.admit(ctx.settings, 0, cost),
                    ctx.budget.admit(ctx.settings, 1, cost),
                ):
                    r = _preview(d, budget_server, "npy")
                    assert _problem(r, 503) == (
                        "the service runs 4 previews or exports at once already "
                        "(export_at_once); send it again shortly"
                    )
                    assert r.headers["retry-after"] == "2"
            assert ctx.budget.running() == (1, cost.memory_bytes)
        assert ctx.budget.running() == (0, 0)
        assert _preview(viewer, budget_server, "summary").status_code == 200
