"""The design line: parsing, smoothing, and station s / signed offset d of every cell.

Sign convention (one for the whole design package)::

        swale side        design line (direction of travel ->)       embankment side
        d < 0  (left)  <------------------|------------------>  d > 0  (right)

s is the arc length [m] of the nearest point of the line from its first vertex. Past the
ends, e > 0 is the distance beyond the end along the end segment and d is the lateral
offset from that segment's line; elsewhere e = 0 and |d| is the exact distance to the line.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import partial

import numpy as np
from scipy import ndimage

from embank.design.errors import GeometryError, SpecError
from embank.terrain.frame import MapFrame

MIN_LINE_LENGTH_M = 1.0
MAX_LINE_VERTICES = 10_000
MAX_SMOOTHING_ITERATIONS = 8


def parse_line(value) -> np.ndarray:
    """A design line from a list of [x, y(, z)], {"points": ..., "smoothing": ...} or COMPAS Polyline JSON.

    Returns a read-only (N, 2) float64 array; raises SpecError("design_line ...").
    """
    smoothing = 0
    if isinstance(value, dict):
        if "data" in value and isinstance(
            value["data"], dict
        ):  # COMPAS: {"dtype", "data": {"points"}}
            value = value["data"]
        smoothing = (
            value.get("smoothing", {}).get("iterations", 0)
            if isinstance(value.get("smoothing"), dict)
            else 0
        )
        if type(smoothing) is not int or not 0 <= smoothing <= MAX_SMOOTHING_ITERATIONS:
            raise SpecError(
                "design_line.smoothing.iterations",
                f"must be an integer in 0..{MAX_SMOOTHING_ITERATIONS}, got {smoothing!r}",
            )
        value = value.get("points")
    try:
        pts = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise SpecError("design_line", "must be a list of [x, y] points") from None
    if pts.ndim != 2 or pts.shape[1] not in (2, 3) or pts.shape[0] < 2:
        raise SpecError(
            "design_line", f"must hold at least 2 points of [x, y], got shape {pts.shape}"
        )
    if pts.shape[0] > MAX_LINE_VERTICES:
        raise SpecError(
            "design_line",
            f"has {pts.shape[0]:,} vertices, over the limit of {MAX_LINE_VERTICES:,}",
        )
    if not np.isfinite(pts).all():
        raise SpecError("design_line", "holds a non-finite coordinate")
    pts = pts[:, :2]
    keep = np.r_[True, np.any(np.diff(pts, axis=0) != 0, axis=1)]
    pts = pts[keep]
    length_m = line_length_m(pts)
    if pts.shape[0] < 2 or length_m < MIN_LINE_LENGTH_M:
        raise SpecError(
            "design_line", f"is too short: {length_m:.3g} m, needs >= {MIN_LINE_LENGTH_M} m"
        )
    from shapely.geometry import LineString

    if not LineString(pts).is_simple:
        raise SpecError("design_line", "intersects itself")
    pts = smooth_line(pts, iterations=smoothing)
    pts.flags.writeable = False
    return pts


def line_length_m(line_xy: np.ndarray) -> float:
    return float(np.hypot(*np.diff(line_xy, axis=0).T).sum())


def smooth_line(line_xy: np.ndarray, *, iterations: int) -> np.ndarray:
    """Chaikin corner cutting (1/4, 3/4 points), end points kept; a new array."""
    pts = np.array(line_xy, dtype=np.float64)
    for _ in range(iterations):
        a, b = pts[:-1], pts[1:]
        q = 0.75 * a + 0.25 * b
        r = 0.25 * a + 0.75 * b
        mid = np.empty((2 * len(a), 2))
        mid[0::2], mid[1::2] = q, r
        pts = np.vstack([pts[:1], mid[1:-1], pts[-1:]]) if len(a) > 1 else pts
    return pts


@dataclass(frozen=True, eq=False)
class StationField:
    """s, d, e on the window rows[row0:row1], cols[col0:col1] of a frame (arrays float64)."""

    window: tuple[int, int, int, int]  # row0, row1, col0, col1
    s_m: np.ndarray
    d_m: np.ndarray
    e_m: np.ndarray
    length_m: float

    @property
    def slices(self) -> tuple[slice, slice]:
        r0, r1, c0, c1 = self.window
        return slice(r0, r1), slice(c0, c1)


def station_offset(
    frame: MapFrame, line_xy: np.ndarray, *, max_offset_m: float | None = None
) -> StationField:
    """Station s, signed offset d and overshoot e of the cells near the line.

    The start segment of each cell comes from a Euclidean feature transform of the
    rasterised line; each cell then steps to a neighbouring segment while that one is
    strictly nearer, and s and d are exact to the segment it ends on. That is the nearest
    segment wherever the nearest point is unique within the local reach of the line (all
    cells closer to the line than its radius of curvature); on a medial axis far from a
    curved line a cell may settle on the other, nearly as near, branch.

    Parameters
    ----------
    frame : the grid.
    line_xy : (N, 2) vertices in site coordinates, N >= 2, at least one inside the frame.
    max_offset_m : evaluate only the window of the line's bounding box grown by this much,
        and in it only the cells within about max_offset_m of the line (the others get NaN);
        None evaluates every cell of the frame.

    Returns
    -------
    StationField with arrays of the window's shape.
    """
    line_xy = np.asarray(line_xy, dtype=np.float64)
    window = _window(frame, line_xy, max_offset_m)
    r0, r1, c0, c1 = window
    n_cells = (r1 - r0) * (c1 - c0)
    fill = np.empty if max_offset_m is None else partial(np.full, fill_value=np.nan)
    out = [fill(n_cells) for _ in range(3)]
    segments = _segments(line_xy)
    for cell, _, values in _field_chunks(frame, window, line_xy, segments, max_offset_m):
        for target, v in zip(out, values, strict=True):
            target[cell] = v
    length_m = float(segments[2][-1])
    s_m, d_m, e_m = (v.reshape(r1 - r0, c1 - c0) for v in out)
    return StationField(window, s_m, d_m, e_m, length_m)


@dataclass(frozen=True, eq=False)
class StationBand:
    """s, d, e of the band cells: within max_offset_m of the line (|d| and e), row-major.

    flat : int64 flat indices of the cells into the whole frame.
    """

    flat: np.ndarray
    s_m: np.ndarray
    d_m: np.ndarray
    e_m: np.ndarray
    length_m: float


def station_band(frame: MapFrame, line_xy: np.ndarray, *, max_offset_m: float) -> StationBand:
    """station_offset of the cells with |d| <= max_offset_m and e <= max_offset_m only.

    The same values as station_offset(frame, line_xy, max_offset_m=max_offset_m) at those
    cells, without its window-sized arrays (touching fresh memory is a large part of the
    cost of those on a fine grid).

    Returns
    -------
    StationBand with (n,) arrays in row-major order of the cells.
    """
    line_xy = np.asarray(line_xy, dtype=np.float64)
    window = _window(frame, line_xy, max_offset_m)
    r0, r1, c0, c1 = window
    segments = _segments(line_xy)
    # room for every window cell; the pages past the band's end are never touched
    size = (r1 - r0) * (c1 - c0)
    flat = np.empty(size, dtype=np.int64)
    out = [np.empty(size) for _ in range(3)]
    n = 0
    chunks = _field_chunks(frame, window, line_xy, segments, max_offset_m)
    for _, (rows, cols), (s_m, d_m, e_m) in chunks:
        keep = np.abs(d_m) <= max_offset_m
        keep &= e_m <= max_offset_m
        k = np.flatnonzero(keep)
        end = n + k.size
        np.multiply(np.take(rows, k) + r0, frame.cols, out=flat[n:end])
        flat[n:end] += np.take(cols, k) + c0
        for target, values in zip(out, (s_m, d_m, e_m), strict=True):
            np.take(values, k, out=target[n:end])
        n = end
    s_m, d_m, e_m = (v[:n] for v in out)
    return StationBand(flat[:n], s_m, d_m, e_m, float(segments[2][-1]))


_CHUNK_CELLS = 1 << 15  # window cells per row block of the station field (temporaries in cache)


def _segments(line_xy):
    """(segment vectors, segment lengths, cumulative length at the vertices)."""
    seg = np.diff(line_xy, axis=0)
    seg_len = np.hypot(seg[:, 0], seg[:, 1])
    return seg, seg_len, np.r_[0.0, np.cumsum(seg_len)]


def _field_chunks(frame, window, line_xy, segments, max_offset_m):
    """Yield (window flat indices, (window rows, cols), (s, d, e)) per chunk of evaluated cells.

    The cells evaluated are those of the window within about max_offset_m of the line
    (all of them for None), in row-major order; each is independent of the others.
    """
    r0, r1, c0, c1 = window
    res = frame.resolution_m
    seg, seg_len, cum = segments
    labels, idx = _nearest_marked_cell(frame, window, line_xy, seg_len)
    n_cols = c1 - c0
    reach2 = None
    if max_offset_m is not None:  # the raster is within res/sqrt(2) of the line
        reach_cells = max_offset_m / res + 1.5
        reach2 = reach_cells * reach_cells
    table = _segment_table(line_xy, seg, seg_len)
    flat_labels = labels.ravel()
    block_rows = max(1, _CHUNK_CELLS // n_cols)
    # squared cell distances in int32 unless a window side could overflow it (> 32767 cells)
    dist_type = np.int32 if max(r1 - r0, n_cols) < 32_768 else np.int64
    for ra in range(0, r1 - r0, block_rows):
        rb = min(ra + block_rows, r1 - r0)
        idx_row, idx_col = idx[0, ra:rb], idx[1, ra:rb]  # int32
        if reach2 is None:
            cell = np.arange(ra * n_cols, rb * n_cols)
            nearest = idx_row.ravel().astype(np.int64) * n_cols + idx_col.ravel()
        else:
            dist2 = idx_row.astype(dist_type) - np.arange(ra, rb, dtype=dist_type)[:, None]
            dist2 *= dist2
            d_col = idx_col.astype(dist_type) - np.arange(n_cols, dtype=dist_type)[None, :]
            d_col *= d_col
            dist2 += d_col
            local = np.flatnonzero(dist2.ravel() <= reach2)
            if local.size == 0:
                continue
            cell = local + ra * n_cols
            nearest = idx_row.ravel()[local].astype(np.int64) * n_cols + idx_col.ravel()[local]
        cell_row, cell_col = np.divmod(cell, n_cols)
        px = frame.origin_x_m + ((cell_col + c0) + 0.5) * res
        py = frame.origin_y_m + ((cell_row + r0) + 0.5) * res
        j, d2, along, lateral = _descend(table, np.take(flat_labels, nearest), px, py)
        yield cell, (cell_row, cell_col), _station(table, cum, j, d2, along, lateral)


def _segment_table(line_xy, seg, seg_len):
    """(n_seg, 5): start x, start y, unit direction x, y, length per segment (one row gather)."""
    return np.ascontiguousarray(
        np.stack(
            [line_xy[:-1, 0], line_xy[:-1, 1], seg[:, 0] / seg_len, seg[:, 1] / seg_len, seg_len],
            axis=1,
        )
    )


def _station(table, cum, j, d2, along, lateral):
    """(s, d, e) of points from their final segment j and their measures to it."""
    length_j = table[j, 4]
    n_seg = table.shape[0]
    before = (j == 0) & (along < 0)
    after = (j == n_seg - 1) & (along > length_j)
    s_m = np.take(cum, j) + np.minimum(np.maximum(along, 0.0), length_j)
    e_m = np.zeros(j.size)
    e_m[before] = -along[before]
    e_m[after] = along[after] - length_j[after]
    d_m = np.sqrt(d2)
    np.copysign(d_m, lateral, out=d_m)
    overshoot = before | after
    d_m[overshoot] = lateral[overshoot]
    return s_m, d_m, e_m


def _measure(table, j, cx, cy):
    """(squared distance, along, lateral) of points (cx, cy) to their segments j."""
    ax, ay, ux, uy, length = np.take(table, j, axis=0).T
    dx = cx - ax
    dy = cy - ay
    along = dx * ux
    along += dy * uy
    lateral = dx * uy
    lateral -= dy * ux
    beyond = np.minimum(along, 0.0)
    beyond += np.maximum(along - length, 0.0)  # along - clip(along, 0, length), exactly
    beyond *= beyond
    d2 = lateral * lateral
    d2 += beyond
    return d2, along, lateral


def _descend(table, j, px, py):
    """Step each point's segment index to a neighbour while that one is strictly nearer.

    Returns (j, squared distance, along, lateral) of each point to its final segment; along
    is measured from the segment's start, lateral > 0 right of the line (embankment side).

    The first pass tries both neighbours (the one before wins a tie of the two). A point that
    moved never turns back: the segment it came from is farther than the one it is on, so
    later passes try the next segment in its direction only, and the measures of the
    segment it moved to are those that won (one formula, so the same bits as measuring
    again).
    """
    n_seg = table.shape[0]
    j = j.astype(np.intp)  # a copy
    d2, along, lateral = _measure(table, j, px, py)
    step = np.zeros(j.size, dtype=np.intp)
    for k in (-1, 1):  # d2, along, lateral: of the nearest so far
        d2_k, along_k, lateral_k = _measure(table, np.clip(j + k, 0, n_seg - 1), px, py)
        better = d2_k < d2
        step[better] = k
        d2[better], along[better], lateral[better] = (
            d2_k[better],
            along_k[better],
            lateral_k[better],
        )
    cells = np.flatnonzero(step)
    direction = step[cells]
    j[cells] += direction
    while cells.size:
        candidate = j[cells] + direction
        valid = (candidate >= 0) & (candidate < n_seg)  # a clamped candidate is no better
        cells, direction, candidate = cells[valid], direction[valid], candidate[valid]
        d2_k, along_k, lateral_k = _measure(table, candidate, px[cells], py[cells])
        better = d2_k < d2[cells]
        cells, direction = cells[better], direction[better]
        j[cells] = candidate[better]
        d2[cells], along[cells], lateral[cells] = d2_k[better], along_k[better], lateral_k[better]
    return j, d2, along, lateral


def _window(
    frame: MapFrame, line_xy: np.ndarray, max_offset_m: float | None
) -> tuple[int, int, int, int]:
    if max_offset_m is None:
        return 0, frame.rows, 0, frame.cols
    res = frame.resolution_m
    lo = line_xy.min(axis=0) - max_offset_m
    hi = line_xy.max(axis=0) + max_offset_m
    c0 = max(0, int(math.floor((lo[0] - frame.origin_x_m) / res)))
    c1 = min(frame.cols, int(math.ceil((hi[0] - frame.origin_x_m) / res)))
    r0 = max(0, int(math.floor((lo[1] - frame.origin_y_m) / res)))
    r1 = min(frame.rows, int(math.ceil((hi[1] - frame.origin_y_m) / res)))
    return r0, max(r1, r0 + 1), c0, max(c1, c0 + 1)


def _nearest_marked_cell(frame, window, line_xy, seg_len):
    """(labels, idx): the rasterised line and, per window cell, the (row, col) of its nearest
    marked cell (Euclidean feature transform, int32); labels holds the segment index of the
    marked cells (int32, -1 elsewhere)."""
    r0, r1, c0, c1 = window
    res = frame.resolution_m
    steps = np.maximum(1, np.ceil(seg_len / (0.5 * res)).astype(np.int64))
    seg_id = np.repeat(np.arange(len(seg_len)), steps)
    start = np.r_[0, np.cumsum(steps)[:-1]]
    frac = (np.arange(steps.sum()) - np.repeat(start, steps)) / np.repeat(steps, steps)
    a = line_xy[:-1][seg_id]
    b = line_xy[1:][seg_id]
    sx = a[:, 0] + frac * (b[:, 0] - a[:, 0])
    sy = a[:, 1] + frac * (b[:, 1] - a[:, 1])
    col = np.floor((sx - frame.origin_x_m) / res).astype(np.int64) - c0
    row = np.floor((sy - frame.origin_y_m) / res).astype(np.int64) - r0
    inside = (row >= 0) & (row < r1 - r0) & (col >= 0) & (col < c1 - c0)
    if not inside.any():
        raise GeometryError("line_xy does not cross the frame")
    labels = np.full((r1 - r0, c1 - c0), -1, dtype=np.int32)
    labels[row[inside], col[inside]] = seg_id[inside]
    idx = ndimage.distance_transform_edt(labels < 0, return_distances=False, return_indices=True)
    return labels, idx
