"""service.http.export_budget: every format's cost counted before the work, the role's limits,
and the previews and exports at once."""

import threading

import numpy as np
import pytest

from embank.design.mesh_plan import MAX_PAIRS_PER_CHUNK, raster_pairs, rasterize_mesh
from embank.service.errors import NotReady, PayloadTooLarge, TooManyRequests
from embank.service.http.export_budget import (
    FORMATS,
    ExportBudget,
    check_cost,
    export_cost,
    plan_pairs,
)
from embank.service.settings import Settings
from embank.terrain.frame import MapFrame

FRAME = MapFrame(0.0, 0.0, 1.0, 10, 20)  # 200 cells, 9 x 19 blocks
BIG = {"viewer": 10**12}


def test_a_mesh_counts_a_vertex_per_cell_and_two_triangles_per_block():
    cost = export_cost("stl", FRAME)
    assert (cost.cells, cost.faces) == (200, 2 * 9 * 19)
    assert cost.output_bytes == 84 + 50 * 342  # binary STL: header and 50 bytes a triangle
    assert cost.memory_bytes == FORMATS["stl"].memory_per_cell * 200


def test_a_map_counts_its_cells_and_no_faces():
    cost = export_cost("npy", FRAME)
    assert (cost.cells, cost.faces, cost.output_bytes) == (200, 0, 128 + 4 * 200)


def test_step_counts_every_step_th_cell_and_compute_the_whole_frame():
    cost = export_cost("hops", FRAME, step=3, compute=True)
    assert (cost.cells, cost.faces) == (4 * 7, 2 * 3 * 6)
    assert cost.memory_bytes == FORMATS["hops"].memory_per_cell * 28 + 400 * 200


def test_every_mesh_format_is_bounded_by_cells_with_role_format_winning():
    settings = Settings(export_max_cells={"viewer": 100, "viewer:glb": 1000})
    check_cost(settings, "viewer", export_cost("glb", FRAME))
    check_cost(settings, "viewer", export_cost("tif", MapFrame(0.0, 0.0, 1.0, 100, 100)))
    for fmt in ("landxml", "obj", "stl", "ply", "3dm", "compas", "hops"):
        with pytest.raises(PayloadTooLarge) as caught:
            check_cost(settings, "viewer", export_cost(fmt, FRAME))
        what = "Hops mesh output" if fmt == "hops" else f"{fmt} export"
        assert caught.value.detail == (
            f"a {what} of 200 cells is over the limit of 100 cells for role 'viewer' "
            "(export_max_cells); the map itself is offered as format=tif or npy"
        )


def test_output_bytes_bound_every_format_maps_included():
    settings = Settings(export_max_bytes={"viewer": 928}, export_memory_bytes=BIG)
    check_cost(settings, "viewer", export_cost("npy", FRAME))  # 128 + 4 x 200 bytes
    with pytest.raises(PayloadTooLarge) as caught:
        check_cost(settings, "viewer", export_cost("npy", MapFrame(0.0, 0.0, 1.0, 20, 20)))
    assert caught.value.detail == (
        "a npy export of 400 cells makes about 1,728 bytes, over the limit of 928 bytes "
        "for role 'viewer' (export_max_bytes)"
    )


def test_memory_is_bounded_per_role_and_by_the_total():
    settings = Settings(export_memory_bytes={"viewer": 10_000}, export_memory_total_bytes=50_000)
    with pytest.raises(PayloadTooLarge) as caught:
        check_cost(settings, "viewer", export_cost("json", FRAME, compute=True))
    assert caught.value.detail == (
        "a json export of 200 cells needs about 89,600 bytes of memory, over the limit of "
        "10,000 bytes for role 'viewer' (export_memory_bytes)"
    )
    with pytest.raises(PayloadTooLarge, match=r"over the 50,000 bytes of all previews"):
        check_cost(settings, "admin", export_cost("json", FRAME, compute=True))


def test_a_mesh_plan_preview_counts_its_cell_triangle_pairs():
    # one triangle over the whole 10 x 20 frame, twice: 200 cells in each bounding box
    spec = {
        "kind": "mesh_plans",
        "plans": [
            {"vertices": [[0, 0, 1], [20, 0, 1], [0, 10, 1]], "faces": [[0, 1, 2], [0, 1, 2]]}
        ],
    }
    assert plan_pairs(spec, FRAME) == (400, 1)
    assert plan_pairs({"kind": "embankment"}, FRAME) == (0, 0)
    settings = Settings(preview_max_plan_pairs=399)
    with pytest.raises(PayloadTooLarge) as caught:
        check_cost(settings, "viewer", export_cost("summary", FRAME, plan_pairs=400))
    assert caught.value.detail == (
        "the mesh plans of this preview test 400 cell-triangle pairs, over the limit of 399 "
        "(preview_max_plan_pairs); send fewer or smaller triangles"
    )


def test_a_face_larger_than_a_chunk_is_rasterized_in_pieces_to_the_same_heights():
    frame = MapFrame(0.0, 0.0, 1.0, 600, 600)  # 360,000 cells under one face: > a chunk
    vertices = np.array([[0.0, 0.0, 0.0], [600.0, 0.0, 600.0], [0.0, 600.0, 0.0]])
    faces = np.array([[0, 1, 2]])
    assert raster_pairs(frame, vertices, faces) == 360_000 > MAX_PAIRS_PER_CHUNK
    z = rasterize_mesh(frame, vertices, faces)
    x, y = frame.cell_centers()
    under = x + y <= 600 + 1e-9
    assert np.array_equal(np.isnan(z), ~under)
    np.testing.assert_allclose(z[under], x[under], atol=1e-9)  # the plane z = x


def test_a_token_runs_at_most_export_per_token_and_all_at_most_export_at_once():
    settings = Settings(export_per_token=2, export_at_once=3)
    budget, cost = ExportBudget(), export_cost("npy", FRAME)
    with budget.admit(settings, 1, cost), budget.admit(settings, 1, cost):
        with pytest.raises(TooManyRequests) as caught, budget.admit(settings, 1, cost):
            pass
        assert caught.value.status == 429 and caught.value.headers == {"Retry-After": "2"}
        assert "(export_per_token)" in caught.value.detail
        with (
            budget.admit(settings, 2, cost),
            pytest.raises(NotReady, match=r"3 previews or exports at once already"),
            budget.admit(settings, 3, cost),
        ):
            pass
    assert budget.running() == (0, 0)


def test_the_memory_in_flight_is_bounded_and_a_memory_error_is_a_503():
    cost = export_cost("npy", FRAME)  # 3,200 bytes
    settings = Settings(export_memory_total_bytes=5_000)
    budget = ExportBudget()
    with (
        budget.admit(settings, 1, cost),
        pytest.raises(NotReady, match=r"3,200 of the 5,000 bytes .* are taken"),
        budget.admit(settings, 2, cost),
    ):
        pass
    with pytest.raises(NotReady) as caught, budget.admit(settings, 1, cost):
        raise MemoryError
    assert caught.value.detail.startswith("the npy export of 200 cells ran out of memory")
    assert caught.value.headers == {"Retry-After": "2"}
    assert budget.running() == (0, 0)


def test_the_budget_is_safe_across_threads():
    settings = Settings(export_per_token=1000, export_at_once=1000)
    budget, cost = ExportBudget(), export_cost("npy", FRAME)

    def work():
        for _ in range(200):
            with budget.admit(settings, 7, cost):
                pass

    threads = [threading.Thread(target=work) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert budget.running() == (0, 0)


def test_default_export_limits_bound_every_role():
    settings = Settings()
    assert settings.export_max_cells == {
        "viewer": 250_000,
        "excavator": 1_000_000,
        "designer": 1_000_000,
        "admin": 1_000_000,
    }
    assert settings.export_memory_bytes["viewer"] == 128 * 1024**2
