"""Water on a height field: depression filling, D8 flow, flow accumulation, ponds and outlets.

Method (vectorised numpy and scipy, no Python loop over cells)::

    1. D8 receivers   every cell drains to its steepest strictly lower 8-neighbour
                      (drop / distance); cells without one are sinks (pits, flats, outlets)
    2. basins         every cell follows its receivers to its sink; the cells of one sink
                      are one basin (the trees of the receiver forest, found by
                      pointer doubling)
    3. spill graph    two neighbouring cells of two basins join them at max(z_a, z_b);
                      a basin with border cells joins the outside at its lowest one
    4. water level    of a basin: the minimax path cost from the outside in that graph,
                      read off its minimum spanning tree (scipy.sparse.csgraph);
                      filled = max(z, level of the cell's basin)
    5. routing        a sink drains to the cell where its tree edge enters the next basin
                      (or off the map at its lowest border cell), so every cell has one
                      path off the map; accumulation adds up along the paths, level by
                      level from the sources

Steps 2 to 4 are priority-flood (Barnes, Lehman & Mulla 2014, "Priority-flood: an optimal
depression-filling and watershed-labeling algorithm", Computers & Geosciences 62) run on
the graph of basins instead of the cells, as in Barnes (2016) "Parallel priority-flood
depression filling for trillion cell digital elevation models": the same filled surface,
since a cell can reach its sink without climbing and its sink the outside over the spill
heights of the basins in between. Why not a library: pysheds and pyflwdir (on the package
index) compile their kernels with numba (llvmlite, and seconds of JIT warm-up in the first
request of a service process); richdem has no release since 2018; the loop-free form here
needs only scipy (its cost on 1 M cells: ``bench/design.py --only-checks``).

Border cells, where water leaves the map, are the cells on the frame edge and the cells
next to an unknown (NaN) cell: a survey hole counts as a way out. Unknown cells hold no
water and carry no flow. Flats drain along the spanning tree to their way out (no
Garbrecht-Martz gradient away from higher ground), so directions on a flat are valid
but arbitrary; the filled surface and the ponds do not depend on them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import breadth_first_order, minimum_spanning_tree

from embank.terrain.elevation_map import ElevationMap
from embank.terrain.errors import HydrologyError
from embank.terrain.frame import MapFrame
from embank.terrain.hydrology_ponds import Pond, ponds_in, water_map

# D8 neighbours (drow, dcol) and 1 / distance in cells
_D8 = ((-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1))
_INV_DIST = tuple(1.0 / np.hypot(dr, dc) for dr, dc in _D8)
# each neighbouring pair once
_HALF = ((0, 1), (1, -1), (1, 0), (1, 1))


@dataclass(frozen=True, eq=False)
class SurfaceFlow:
    """Where water goes on a map.

    filled_m : (rows, cols) float32, the surface with every depression filled to its spill
        height (NaN where the map is unknown); exact: every level is some cell's height, a
        float32 value (the fill runs in float32, half the memory of float64, no rounding).
    depth_m : (rows, cols) float64, filled - z: the depth of standing water (0 off ponds),
        exact (a float32 difference rounds near 0 m, where z and filled differ in exponent).
    receiver : (rows * cols,) int64, the flat index each cell drains to; -1 at outlets
        (water leaves the map there) and at unknown cells.
    accumulation_cells : (rows, cols) float64, cells draining through each cell, itself
        included (0 at unknown cells).
    outlets : (K,) int64 flat indices of the outlets, the most draining first.
    """

    frame: MapFrame
    filled_m: np.ndarray
    depth_m: np.ndarray
    receiver: np.ndarray
    accumulation_cells: np.ndarray
    outlets: np.ndarray

    def accumulation_m2(self) -> np.ndarray:
        """(rows, cols) catchment area [m2] draining through each cell."""
        return self.accumulation_cells * self.frame.cell_area_m2


@dataclass(frozen=True, eq=False)
class FilledSurface:
    """A map with its depressions filled: filled_m and depth_m as in SurfaceFlow."""

    frame: MapFrame
    filled_m: np.ndarray
    depth_m: np.ndarray


@dataclass(frozen=True, eq=False)
class _Fill:
    """Steps 1 to 4 of the module docstring, what routing (step 5) builds on."""

    known: np.ndarray
    receiver: np.ndarray
    sinks: np.ndarray
    exit_cell: np.ndarray
    entry_cell: np.ndarray
    to_outside: np.ndarray
    filled_m: np.ndarray
    depth_m: np.ndarray


def surface_flow(surface: ElevationMap) -> SurfaceFlow:
    """Fill the depressions of a map and route its water off the map (module docstring)."""
    fill = _fill(surface)
    rows, cols = surface.frame.shape
    routed = _route(fill.receiver, fill.sinks, fill.exit_cell, fill.entry_cell, fill.to_outside)
    acc = flow_accumulation(routed, fill.known.ravel())
    outlets = np.flatnonzero(fill.known.ravel() & (routed < 0))
    outlets = outlets[np.argsort(-acc[outlets], kind="stable")]
    return SurfaceFlow(
        surface.frame, fill.filled_m, fill.depth_m, routed, acc.reshape(rows, cols), outlets
    )


def filled_surface(surface: ElevationMap) -> FilledSurface:
    """The map with its depressions filled (steps 1 to 4), without routing the water: what
    ponds need, at about two thirds of surface_flow's time."""
    fill = _fill(surface)
    return FilledSurface(surface.frame, fill.filled_m, fill.depth_m)


def d8_receivers(z_m: np.ndarray) -> np.ndarray:
    """(rows * cols,) int64 flat index of each cell's steepest strictly lower 8-neighbour, -1 if none.

    z_m : (rows, cols) float heights, NaN unknown (never a receiver, never drains).
    Ties go to the first neighbour in row-major order. The slopes are taken in the heights'
    own precision (float32 heights: float32 slopes, half the memory traffic of float64); a
    difference of two heights keeps its sign in any precision, so "strictly lower" is exact.
    """
    rows, cols = z_m.shape
    dtype = np.float32 if z_m.dtype == np.float32 else np.float64
    z_m = np.asarray(z_m, dtype=dtype)
    padded = np.full((rows + 2, cols + 2), np.inf, dtype=dtype)
    padded[1:-1, 1:-1] = np.where(np.isnan(z_m), np.inf, z_m)
    best = np.zeros((rows, cols), dtype=dtype)
    which = np.full((rows, cols), -1, dtype=np.int8)
    slope = np.empty((rows, cols), dtype=dtype)
    steeper = np.empty((rows, cols), dtype=bool)
    for k, (dr, dc) in enumerate(_D8):  # in place: a fresh array costs as much as the math
        neighbour = padded[1 + dr : 1 + dr + rows, 1 + dc : 1 + dc + cols]
        np.subtract(z_m, neighbour, out=slope)
        if _INV_DIST[k] != 1.0:
            slope *= dtype(_INV_DIST[k])
        np.greater(slope, best, out=steeper)  # NaN compares False
        np.copyto(best, slope, where=steeper)
        np.copyto(which, np.int8(k), where=steeper)
    steps = np.array([dr * cols + dc for dr, dc in _D8], dtype=np.int64)
    flat = np.arange(rows * cols, dtype=np.int64)
    out = which.ravel()
    return np.where(out >= 0, flat + steps[out], -1)


def flow_accumulation(receiver: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """(n,) float64: the sum of weight over each cell and all cells draining through it.

    receiver : (n,) int64 flat receiver of each cell, -1 at outlets; the graph must be a
        forest (every path ends at an outlet). weight : (n,) per-cell weight (bool or float).
    Sources first: a cell passes its sum on once all its donors have passed theirs.
    """
    acc = np.asarray(weight, dtype=np.float64).copy()
    has = receiver >= 0
    donors = np.bincount(receiver[has], minlength=receiver.size)
    frontier = np.flatnonzero(has & (donors == 0))
    stamp = np.empty(receiver.size, dtype=np.int64)
    while frontier.size:
        target = receiver[frontier]
        keep = target >= 0
        if not keep.all():
            frontier, target = frontier[keep], target[keep]
        np.add.at(acc, target, acc[frontier])
        np.subtract.at(donors, target, 1)
        ready = target[donors[target] == 0]
        # each ready cell once, without a sort: of repeated indices the last write stays
        k = np.arange(ready.size)
        stamp[ready] = k
        frontier = ready[stamp[ready] == k]
    return acc


def ponds(
    flow: SurfaceFlow | FilledSurface,
    *,
    min_depth_m: float = 0.0,
    min_volume_m3: float = 0.0,
    mask: np.ndarray | None = None,
) -> tuple[list[Pond], np.ndarray]:
    """(ponds, labels): patches of standing water at least min_depth_m deep and min_volume_m3 large.

    mask : optional (rows, cols) bool; only ponds touching it are kept.
    labels : (rows, cols) int32, the pond's label per cell, 0 elsewhere (dropped ponds too).
    Deepest first (terrain.hydrology_ponds, which labels a surface once for many masks).
    """
    water = water_map(flow)
    found = ponds_in(water, min_depth_m=min_depth_m, min_volume_m3=min_volume_m3, mask=mask)
    return found, water.labels(np.array([p.label for p in found], dtype=np.int64))


def upstream_of(receiver: np.ndarray, target: np.ndarray) -> np.ndarray:
    """(N,) bool: the cells whose water passes through a target cell on its way off the map.

    receiver : (N,) int64 as SurfaceFlow.receiver (-1 where the path ends).
    target : (N,) bool, the cells to drain into (they are upstream of themselves).
    Pointer jumping: after round k a cell knows the first 2**k cells of its path.
    """
    hit = np.asarray(target, dtype=bool).copy()
    ahead = np.asarray(receiver, dtype=np.int64).copy()
    live = np.flatnonzero(ahead >= 0)
    while live.size:
        nxt = ahead[live]
        hit[live] |= hit[nxt]
        ahead[live] = ahead[nxt]
        live = live[ahead[live] >= 0]
    return hit


def reaches(receiver: np.ndarray, target: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """(S,) bool: whether the water of each start cell passes a target cell (itself included).

    receiver : (N,) int64 as SurfaceFlow.receiver (-1 where the path ends); target : (N,)
    bool; starts : (S,) flat indices. The starts walk down their paths together; a walker
    that steps onto a cell another has walked merges into it (the same way on from there),
    so no cell is walked twice: the time of the cells below the starts, not of the map
    (upstream_of answers for every cell at once, in log2(path length) passes over the map).
    """
    target = np.asarray(target, dtype=bool)
    starts = np.asarray(starts, dtype=np.int64)
    hit = np.zeros(starts.size, dtype=bool)
    into = np.arange(starts.size)  # the walker each one merged into (itself: not merged)
    owner = np.full(receiver.size, -1, dtype=np.int64)  # the walker that walked each cell
    ids, cell = into.copy(), starts.copy()
    while ids.size:
        at_target = target[cell]
        hit[ids[at_target]] = True
        before = owner[cell]
        merged = (before >= 0) & ~at_target
        into[ids[merged]] = before[merged]
        go = ~(at_target | merged)
        ids, cell = ids[go], cell[go]
        owner[cell] = ids  # of walkers meeting on one cell, the last one's write stays
        first = owner[cell] == ids
        into[ids[~first]] = owner[cell[~first]]
        ids, cell = ids[first], receiver[cell[first]]
        on = cell >= 0
        ids, cell = ids[on], cell[on]
    while True:  # a merged walker goes the way of the one it merged into
        deeper = into[into]
        if np.array_equal(deeper, into):
            return hit[into]
        into = deeper


Window = tuple[slice, slice]  # rows, cols of a block of a map's cells
COARSE_BLOCK = 8  # cells per side of the blocks of catchment_flow's first guess


def descent_end(surface: ElevationMap, cell: int) -> int:
    """The flat index where water from `cell` stops going down by steepest descent (D8): off
    the map at a sink on its border, or in a pit (whose filling the descent does not see).
    Each step is d8_receivers' choice for that cell (_steepest_neighbour), one cell at a time.
    """
    rows, cols = surface.frame.shape
    z = surface.z_m
    while True:
        down = _steepest_neighbour(z, *divmod(cell, cols))
        if down is None:
            return cell
        cell = down[0] * cols + down[1]


def _steepest_neighbour(z_m: np.ndarray, row: int, col: int) -> tuple[int, int] | None:
    """(row, col) of d8_receivers' receiver of one cell, or None: the same slopes in the
    heights' precision, the same first-wins order, off-map and NaN neighbours never taken."""
    rows, cols = z_m.shape
    dtype = z_m.dtype.type
    here = z_m[row, col]
    best, found = dtype(0), None
    for k, (dr, dc) in enumerate(_D8):
        r, c = row + dr, col + dc
        if not (0 <= r < rows and 0 <= c < cols) or np.isnan(z_m[r, c]):
            continue
        slope = here - z_m[r, c]
        if _INV_DIST[k] != 1.0:
            slope = slope * dtype(_INV_DIST[k])
        if slope > best:
            best, found = slope, (r, c)
    return found


def catchment_flow(
    surface: ElevationMap, target: np.ndarray, *, margin_cells: int = 8
) -> tuple[Window, SurfaceFlow]:
    """The flow on the block of the map around target and the catchment that drains into it.

    target : (rows, cols) bool, the cells whose water matters (a design's footprint).
    The block starts as the bounding box of target and of a first guess of its catchment
    (the water routed on blocks of COARSE_BLOCK x COARSE_BLOCK cells), grown by
    margin_cells; it grows on a side (the margin there four times larger) while cells
    draining into target touch that side, short of the map's own edge, since water from
    beyond may then come in. The routing inside equals the whole map's where water comes
    to target downhill; a depression that the block's edge cuts drains out through that
    edge, so one that would fill and spill back towards target is not seen. Returns (the block's
    rows and cols, its SurfaceFlow); the whole map when target is empty.
    """
    if margin_cells < 1:
        raise HydrologyError(f"margin_cells must be >= 1, got {margin_cells}")
    target = np.asarray(target, dtype=bool)
    rows, cols = surface.frame.shape
    if target.shape != (rows, cols):
        raise HydrologyError(f"target has shape {target.shape}, the map {(rows, cols)}")
    whole = (slice(0, rows), slice(0, cols))
    if not target.any():
        return whole, surface_flow(surface)
    box = _bounds(target)
    first = _bounds(_coarse_upstream(surface, target))
    box = (
        min(box[0], first[0]),
        max(box[1], first[1]),
        min(box[2], first[2]),
        max(box[3], first[3]),
    )
    grow = [margin_cells] * 4  # below row0, above row1, before col0, after col1
    while True:
        r0, r1 = max(0, box[0] - grow[0]), min(rows, box[1] + grow[1])
        c0, c1 = max(0, box[2] - grow[2]), min(cols, box[3] + grow[3])
        frame = surface.frame.sub_frame(r0, c0, r1 - r0, c1 - c0)
        flow = surface_flow(ElevationMap(frame, surface.z_m[r0:r1, c0:c1]))
        inner = (r0 > 0, r1 < rows, c0 > 0, c1 < cols)  # the sides short of the map's edge
        touching = _sides_draining_into(flow.receiver, target[r0:r1, c0:c1], inner)
        if not any(touching):
            return (slice(r0, r1), slice(c0, c1)), flow
        grow = [g * 4 if t else g for g, t in zip(grow, touching, strict=True)]


def _sides_draining_into(
    receiver: np.ndarray, target: np.ndarray, inner: tuple[bool, bool, bool, bool]
) -> tuple[bool, ...]:
    """Whether cells on each side of a block (first row, last row, first col, last col)
    drain into target; False for the sides not inner (on the map's own edge)."""
    n_r, n_c = target.shape
    grid = np.arange(n_r * n_c, dtype=np.int64).reshape(n_r, n_c)
    sides = (grid[0], grid[-1], grid[:, 0], grid[:, -1])
    if not any(inner):
        return (False,) * 4
    starts = [side for side, check in zip(sides, inner, strict=True) if check]
    found = reaches(receiver, target.ravel(), np.concatenate(starts))
    ends = np.cumsum([side.size for side in starts])
    answers = iter(np.split(found, ends[:-1]))
    return tuple(bool(next(answers).any()) if check else False for check in inner)


def _bounds(mask: np.ndarray) -> tuple[int, int, int, int]:
    """(row0, row1, col0, col1) of the bounding box of a mask's True cells (not empty)."""
    in_rows, in_cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    return int(in_rows[0]), int(in_rows[-1]) + 1, int(in_cols[0]), int(in_cols[-1]) + 1


def _coarse_upstream(
    surface: ElevationMap, target: np.ndarray, block: int = COARSE_BLOCK
) -> np.ndarray:
    """(rows, cols) bool: the cells of the blocks (block x block cells, their lowest height)
    whose water, routed on the map of blocks (depressions filled), passes a block of target:
    a first guess of target's catchment, so that catchment_flow mostly routes its block once.
    """
    z_m = surface.z_m
    rows, cols = z_m.shape
    n_r, n_c = -(-rows // block), -(-cols // block)
    heights = np.full((n_r * block, n_c * block), np.nan, dtype=z_m.dtype)
    heights[:rows, :cols] = z_m
    cells = heights.reshape(n_r, block, n_c, block)
    lowest = np.fmin.reduce(np.fmin.reduce(cells, axis=3), axis=1)
    hit = np.zeros((n_r * block, n_c * block), dtype=bool)
    hit[:rows, :cols] = target
    in_target = hit.reshape(n_r, block, n_c, block).any(axis=(1, 3))
    f = surface.frame
    coarse = MapFrame(f.origin_x_m, f.origin_y_m, f.resolution_m * block, n_r, n_c, f.crs)
    routed = surface_flow(ElevationMap(coarse, lowest)).receiver
    up = upstream_of(routed, in_target.ravel()).reshape(n_r, n_c)
    return np.repeat(np.repeat(up, block, axis=0), block, axis=1)[:rows, :cols]


# --- steps --------------------------------------------------------------------------------
def _fill(surface: ElevationMap) -> _Fill:
    rows, cols = surface.frame.shape
    z = surface.z_m  # float32: every water level is some cell's height (SurfaceFlow)
    known = ~np.isnan(z)
    receiver = d8_receivers(surface.z_m)
    border = _border_cells(known)
    basin, sinks = _basins(receiver, known)
    level, exit_cell, entry_cell, to_outside = _water_levels(z, known, border, basin, sinks)
    level = np.r_[level, np.nan]  # basin -1 (unknown cells) reads the NaN at the end
    filled = np.where(known, np.fmax(z, level[basin.reshape(rows, cols)]), np.nan)
    depth = np.where(known, filled.astype(np.float64) - z, np.nan)
    return _Fill(known, receiver, sinks, exit_cell, entry_cell, to_outside, filled, depth)


def _border_cells(known: np.ndarray) -> np.ndarray:
    """Known cells on the frame edge or next to an unknown cell: water leaves the map there."""
    edge = np.zeros(known.shape, dtype=bool)
    edge[0, :] = edge[-1, :] = edge[:, 0] = edge[:, -1] = True
    if known.all():
        return edge
    near_hole = ndimage.binary_dilation(~known, structure=np.ones((3, 3), dtype=bool))
    return known & (edge | near_hole)


def _basins(receiver: np.ndarray, known: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(basin id per cell (-1 unknown), sink flat index per basin).

    The receivers form a forest with one sink per tree: every cell's root is found by
    pointer doubling (root = root[root] until nothing changes, log2 of the longest path
    rounds) on int32 indices, half the time of scipy's connected components on that graph.
    """
    n = receiver.size
    known = known.ravel()
    drains = receiver >= 0
    index = np.dtype(np.int32 if n <= np.iinfo(np.int32).max else np.int64)
    root = np.where(drains, receiver, np.arange(n)).astype(index)
    step = np.empty_like(root)
    while True:
        np.take(root, root, out=step)
        if np.array_equal(step, root):
            break
        root, step = step, root
    sinks = np.flatnonzero(known & ~drains)
    basin_of_sink = np.full(n, -1, dtype=np.int64)
    basin_of_sink[sinks] = np.arange(sinks.size)
    return np.where(known, basin_of_sink[root], -1), sinks


def _spill_edges(z: np.ndarray, known: np.ndarray, basin: np.ndarray):
    """(basin a, basin b, height, cell a, cell b): the lowest spill between each pair of basins.

    Cell a lies in basin a, cell b in basin b; height = max(z_a, z_b).
    """
    rows, cols = z.shape
    flat = np.arange(rows * cols, dtype=np.int64).reshape(rows, cols)
    b2 = basin.reshape(rows, cols)
    parts = []
    for dr, dc in _HALF:
        c0, c1 = max(0, -dc), cols - max(0, dc)
        a = (slice(0, rows - dr), slice(c0, c1))
        b = (slice(dr, rows), slice(c0 + dc, c1 + dc))
        differ = known[a] & known[b] & (b2[a] != b2[b])
        parts.append((flat[a][differ], flat[b][differ]))
    ca = np.concatenate([p[0] for p in parts])
    cb = np.concatenate([p[1] for p in parts])
    zf = z.ravel()
    height = np.fmax(zf[ca], zf[cb])
    ba, bb = basin[ca], basin[cb]
    if not ba.size:
        return ba, bb, height, ca, cb
    key = np.minimum(ba, bb) * (int(basin.max()) + 1) + np.maximum(ba, bb)
    order = np.argsort(key)  # one sort; the minimum per pair by reduceat (a lexsort is slower)
    key, height = key[order], height[order]
    start = np.r_[True, key[1:] != key[:-1]]
    group = np.cumsum(start) - 1
    lowest = np.minimum.reduceat(height, np.flatnonzero(start))
    at_min = np.flatnonzero(height == lowest[group])
    first = at_min[np.r_[True, group[at_min][1:] != group[at_min][:-1]]]
    pick = order[first]
    return ba[pick], bb[pick], height[first], ca[pick], cb[pick]


def _water_levels(z, known, border, basin, sinks):
    """Per basin: water level, exit cell (to the outside, else -1), entry cell in its parent basin.

    Returns (level (n_basins,), exit_cell, entry_cell, parent_is_outside).
    """
    nb = sinks.size
    outside = nb
    zf = z.ravel()
    # a basin with border cells spills out of the map at its lowest border cell; these
    # edges go first, so at equal heights water leaves the map rather than crossing a flat
    bcells = np.flatnonzero(border.ravel())
    order = np.lexsort((zf[bcells], basin[bcells]))
    bcells = bcells[order]
    lowest = bcells[np.r_[True, basin[bcells][1:] != basin[bcells][:-1]]] if bcells.size else bcells
    sa, sb, sheight, sca, scb = _spill_edges(z, known, basin)
    ba = np.r_[basin[lowest], sa]
    bb = np.r_[np.full(lowest.size, outside), sb]
    height = np.r_[zf[lowest], sheight]
    ca = np.r_[lowest, sca]
    cb = np.r_[np.full(lowest.size, -1), scb]
    # weights: the rank of each edge by height + 1 (exact, positive: a sparse zero is no edge)
    rank = np.empty(height.size)
    rank[np.argsort(height, kind="stable")] = np.arange(1, height.size + 1)
    graph = coo_matrix((rank, (ba, bb)), shape=(nb + 1, nb + 1)).tocsr()
    tree = minimum_spanning_tree(graph).tocoo()
    edge_of_rank = np.empty(height.size, dtype=np.int64)
    edge_of_rank[(rank - 1).astype(np.int64)] = np.arange(height.size)
    edge = edge_of_rank[(tree.data - 1).astype(np.int64)]
    _, pred = breadth_first_order(tree, outside, directed=False, return_predecessors=True)
    # the child of each tree edge is the end whose predecessor is the other end
    r, c = tree.row.astype(np.int64), tree.col.astype(np.int64)
    child = np.where(pred[r] == c, r, c)
    parent = np.where(child == r, c, r)
    level = np.full(nb + 1, -np.inf, dtype=z.dtype)
    level[child] = height[edge]
    # the end of the edge in the child basin and the end in the parent basin
    in_child = np.where(ba[edge] == child, ca[edge], cb[edge])
    in_parent = np.where(ba[edge] == child, cb[edge], ca[edge])
    exit_cell = np.full(nb, -1, dtype=np.int64)
    entry_cell = np.full(nb, -1, dtype=np.int64)
    is_out = parent == outside
    exit_cell[child[is_out]] = in_child[is_out]
    entry_cell[child[~is_out]] = in_parent[~is_out]
    anc = np.full(nb + 1, outside, dtype=np.int64)
    anc[child] = parent
    while (anc != outside).any():  # pointer doubling: the highest spill on the way out
        level = np.fmax(level, level[anc])
        anc = anc[anc]
    return level[:nb], exit_cell, entry_cell, exit_cell >= 0


def _route(receiver, sinks, exit_cell, entry_cell, parent_is_outside):
    """Receivers with every sink drained: into the next basin, or out at its exit cell."""
    routed = receiver.copy()
    inner = ~parent_is_outside
    routed[sinks[inner]] = entry_cell[inner]
    out_sinks, exits = sinks[parent_is_outside], exit_cell[parent_is_outside]
    routed[out_sinks] = exits
    routed[exits] = -1  # also where the sink is its own exit (an outlet)
    return routed
