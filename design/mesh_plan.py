"""CAD plans (paper Sect. 4.2): a triangle mesh becomes a desired map on the site frame.

A cell whose centre lies under the mesh (in plan view) gets the height of the topmost
triangle there (barycentric interpolation); every other cell keeps the terrain. A spec may
hold several plans: plan k is active while plans 0..k-1 are complete, and the desired map
layers plans 0..k over the original terrain. Completion rule: a plan is complete when the
mean |current - plan| over the plan's cells (known in the current map) is below
completion.mean_abs_error_m (default 0.05 m).
"""

from __future__ import annotations

import numpy as np

from embank.design.errors import SpecError
from embank.design.result import PartVolumes, PlanStatus, RevisionResult, Volumes
from embank.design.spec import MeshPlanSpec
from embank.terrain.elevation_map import ElevationMap
from embank.terrain.frame import MapFrame
from embank.terrain.parts import Part
from embank.terrain.volumes import cut_fill_from_arrays

# Cell-triangle pairs tested at once: about 280 B of numpy arrays each (~70 MB a chunk).
MAX_PAIRS_PER_CHUNK = 250_000


def rasterize_mesh(frame: MapFrame, vertices_m: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Height of the topmost triangle above each cell centre, NaN where no triangle covers it.

    Parameters
    ----------
    frame : the grid.
    vertices_m : (V, 3) x, y, z in site coordinates.
    faces : (F, 3) vertex indices.

    Returns
    -------
    (rows, cols) float64 array.

    The work is raster_pairs(...) pairs, tested MAX_PAIRS_PER_CHUNK at a time (a face's
    pairs may span chunks), so the memory stays bounded whatever the triangles' sizes.
    """
    tri = vertices_m[faces]  # (F, 3, 3)
    c0, r0, nc, nr = _cell_boxes(frame, tri)
    counts = nc * nr
    ends = np.cumsum(counts)
    out = np.full(frame.cell_count, -np.inf)
    total = int(ends[-1]) if len(ends) else 0
    for start in range(0, total, MAX_PAIRS_PER_CHUNK):
        pair = np.arange(start, min(start + MAX_PAIRS_PER_CHUNK, total))
        t = np.searchsorted(ends, pair, side="right")  # the face of each pair
        local = pair - (ends[t] - counts[t])
        _rasterize_chunk(frame, tri, t, c0[t] + local % nc[t], r0[t] + local // nc[t], out)
    out[np.isneginf(out)] = np.nan
    return out.reshape(frame.shape)


def raster_pairs(frame: MapFrame, vertices_m: np.ndarray, faces: np.ndarray) -> int:
    """The cell-triangle pairs rasterize_mesh tests: each face's bounding box in cells, summed
    (its time is about linear in them; a preview is bounded by this count before it starts)."""
    c0, r0, nc, nr = _cell_boxes(frame, vertices_m[faces])
    return int((nc * nr).sum())


def _cell_boxes(frame: MapFrame, tri: np.ndarray):
    """(first col, first row, cols, rows) of the cell centres in each triangle's bounding box."""
    res = frame.resolution_m
    cx = (tri[:, :, 0] - frame.origin_x_m) / res - 0.5  # fractional col of each vertex
    cy = (tri[:, :, 1] - frame.origin_y_m) / res - 0.5
    c0 = np.clip(np.ceil(cx.min(axis=1) - 1e-9), 0, frame.cols).astype(np.int64)
    c1 = np.clip(np.floor(cx.max(axis=1) + 1e-9), -1, frame.cols - 1).astype(np.int64)
    r0 = np.clip(np.ceil(cy.min(axis=1) - 1e-9), 0, frame.rows).astype(np.int64)
    r1 = np.clip(np.floor(cy.max(axis=1) + 1e-9), -1, frame.rows - 1).astype(np.int64)
    return c0, r0, np.maximum(c1 - c0 + 1, 0), np.maximum(r1 - r0 + 1, 0)


def _rasterize_chunk(frame, tri, t, col, row, out) -> None:
    """Raise out at each (row, col) that lies in its triangle t to the triangle's height."""
    res = frame.resolution_m
    px = frame.origin_x_m + (col + 0.5) * res
    py = frame.origin_y_m + (row + 0.5) * res
    (x0, y0, z0), (x1, y1, z1), (x2, y2, z2) = (tri[t, k].T for k in range(3))
    denom = (y1 - y2) * (x0 - x2) + (x2 - x1) * (y0 - y2)
    ok = np.abs(denom) > 1e-12
    denom = np.where(ok, denom, 1.0)
    l0 = ((y1 - y2) * (px - x2) + (x2 - x1) * (py - y2)) / denom
    l1 = ((y2 - y0) * (px - x2) + (x0 - x2) * (py - y2)) / denom
    l2 = 1.0 - l0 - l1
    eps = 1e-9
    inside = ok & (l0 >= -eps) & (l1 >= -eps) & (l2 >= -eps)
    z = l0 * z0 + l1 * z1 + l2 * z2
    np.maximum.at(out, (row * frame.cols + col)[inside], z[inside])


def plan_revision(
    spec: MeshPlanSpec, original: ElevationMap, current: ElevationMap
) -> RevisionResult:
    """The desired map of the active plan (the first one not complete on current)."""
    frame = original.frame
    heights = [rasterize_mesh(frame, p.vertices_m, p.faces) for p in spec.plans]
    statuses = [
        _status(p.name, z, current, spec.completion_tolerance_m)
        for p, z in zip(spec.plans, heights, strict=True)
    ]
    if not any(s.cells for s in statuses):
        raise SpecError("plans", "no plan covers a cell of the map")
    pending = [i for i, s in enumerate(statuses) if not s.complete]
    active = pending[0] if pending else len(spec.plans) - 1
    z = original.z_m.astype(np.float64)
    part = np.zeros(frame.shape, dtype=np.uint8)
    for zk in heights[: active + 1]:
        covered = ~np.isnan(zk)
        z = np.where(covered, zk, z)
        part[covered] = Part.FRONT_FACE
    desired = original.with_z(np.where(part > 0, z.astype(np.float32), original.z_m))
    return _plan_result(
        spec, original, desired, part, heights[active], active, statuses, bool(pending)
    )


def _status(name: str, plan_z: np.ndarray, current: ElevationMap, tol_m: float) -> PlanStatus:
    cells = ~np.isnan(plan_z) & current.valid_mask
    if not cells.any():
        return PlanStatus(name, 0, float("nan"), False)
    err = float(np.mean(np.abs(current.z_m[cells].astype(np.float64) - plan_z[cells])))
    return PlanStatus(name, int(cells.sum()), err, err < tol_m)


def _plan_result(
    spec, original, desired, part, active_z, active, statuses, pending
) -> RevisionResult:
    from embank.design.balance import within_tolerance

    area = original.frame.cell_area_m2
    cut, fill = cut_fill_from_arrays(original.z_m, desired.z_m, cell_area_m2=area)
    swell = spec.soil.swell_factor
    imbalance = fill - swell * cut
    balanced = within_tolerance(imbalance, fill)
    message = f"plan {active + 1} of {len(spec.plans)} ({spec.plans[active].name}) active"
    if not pending:
        message = "all plans complete"
    volumes = Volumes(
        cut_m3=cut,
        fill_m3=fill,
        swell_factor=swell,
        parts={"front_face": PartVolumes(cut, fill)},
        imbalance_m3=imbalance,
        free_parameter="plan",
        free_value=float(active),
        balanced=balanced,
        message=message,
        active_plan=active,
        plans=tuple(statuses),
    )
    given = spec.plans[active].line_xy
    line = (
        np.array(given) if given is not None else plan_line_xy(original.frame, ~np.isnan(active_z))
    )
    return RevisionResult(
        desired, part, line, volumes, "plan", float(active), balanced, imbalance, message, active
    )


def plan_line_xy(frame: MapFrame, covered: np.ndarray) -> np.ndarray:
    """A 2-point design line along the main axis of a plan's cells (principal component)."""
    x, y = frame.cell_centers()
    pts = np.c_[x[covered], y[covered]]
    if len(pts) < 2:
        return np.repeat(pts[:1], 2, axis=0) if len(pts) else np.zeros((2, 2))
    centre = pts.mean(axis=0)
    _, _, vt = np.linalg.svd(pts - centre, full_matrices=False)
    axis = vt[0]
    t = (pts - centre) @ axis
    return np.array([centre + t.min() * axis, centre + t.max() * axis])
