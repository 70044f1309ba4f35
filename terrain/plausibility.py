"""Plausible heights: the rules a survey's heights must meet before a site takes them.

Three rules, each on a height grid of the site (NaN unknown), each returning the Refusal
that names its figure, or None:

    height bounds       every known height lies within bounds: never beyond +/-12,000 m
                        (EARTH_LIMIT_M), and within the site's known heights +/- a margin
                        once the site has some (``height_bounds_m``)
    spike               no single cell stands more than a limit above the highest, or below
                        the lowest, of its known 8-neighbours; the limit is the larger of a
                        floor in metres and SPIKE_STEPS times the survey's median step
                        between 4-adjacent cells (``worst_spike``)
    reference coverage  a map that becomes the site's reference knows at least a share of
                        the site's cells (``reference_coverage``)

Why the spike rule reads the neighbours' range rather than their median: a cell at the
convex corner of a wall has a neighbour as high as itself, so it stands above none of them,
while a lone wrong cell (3e38 m, a reflection) stands above, or below, every one. The
median step makes the rule scale with the terrain: on a steep slope a summit cell rises
about one step above its neighbours, far below SPIKE_STEPS of them.

The spike rule judges BLOCK_ROWS rows at a time in float32 (memory bounded on any grid);
the figures of the cell a refusal names are read in float64.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from embank.terrain.errors import PlausibilityError

# Beyond any height on Earth: Mount Everest is 8,848.86 m above sea level (China and Nepal's
# survey of 2020), the Challenger Deep about 10,935 m below it (Greenaway et al., 2021).
EARTH_LIMIT_M = 12_000.0
# A summit in steep terrain rises about one median step above its neighbours, a rough outcrop
# a few: twenty leave room for them and for gridding noise, and still catch a lone wrong cell.
SPIKE_STEPS = 20.0
BLOCK_ROWS = 256  # rows the spike rule judges at once: it holds a few blocks, never the grid
MEDIAN_SAMPLE_CELLS = 1_000_000  # cells the median step reads at most

Rule = str  # "height bounds", "spike" or "reference coverage"


@dataclass(frozen=True)
class Refusal:
    """Why a survey's heights are implausible: the rule, and a sentence naming its figure."""

    rule: Rule
    detail: str

    def __str__(self) -> str:
        return f"{self.rule}: {self.detail}"


def survey_refusal(
    z_m: np.ndarray,
    state_z_m: np.ndarray | None,
    *,
    margin_m: float,
    spike_floor_m: float,
    min_reference_share: float,
) -> Refusal | None:
    """The first rule a survey's heights break, or None: height bounds, spike, and (when
    state_z_m is None: the survey becomes the site's reference) reference coverage.

    Parameters
    ----------
    z_m : ndarray of shape (rows, cols)
        The survey's heights [m] on the site's grid, NaN unknown.
    state_z_m : ndarray of shape (rows, cols) or None
        The site's fused heights the survey is fused onto; None for a first survey or a new
        reference (its bounds are then +/-EARTH_LIMIT_M alone: a new reference may move the
        datum).
    """
    low_m, high_m = height_bounds_m(state_z_m, margin_m=margin_m)
    refusal = outside_bounds(z_m, low_m, high_m) or spike_refusal(z_m, floor_m=spike_floor_m)
    if refusal is None and state_z_m is None:
        refusal = reference_coverage(z_m, min_share=min_reference_share)
    return refusal


def height_bounds_m(state_z_m: np.ndarray | None, *, margin_m: float) -> tuple[float, float]:
    """(low, high) [m] a survey's heights must lie within: the known heights of the site's
    state +/- margin_m, clipped to +/-EARTH_LIMIT_M (just that with no state or none known).

    Parameters
    ----------
    state_z_m : ndarray of shape (rows, cols) or None
        The site's fused heights [m], NaN unknown.
    """
    if margin_m < 0:
        raise PlausibilityError(f"margin_m must be >= 0, got {margin_m!r}")
    known = None if state_z_m is None else _known_range_m(state_z_m)
    if known is None:
        return -EARTH_LIMIT_M, EARTH_LIMIT_M
    return max(known[0] - margin_m, -EARTH_LIMIT_M), min(known[1] + margin_m, EARTH_LIMIT_M)


def outside_bounds(z_m: np.ndarray, low_m: float, high_m: float) -> Refusal | None:
    """The refusal naming the known cell furthest outside [low_m, high_m], or None."""
    known = _known_range_m(z_m)
    if known is None or (known[0] >= low_m and known[1] <= high_m):
        return None
    count = int(np.count_nonzero(z_m < low_m)) + int(np.count_nonzero(z_m > high_m))
    above = known[1] - high_m >= low_m - known[0]  # the furthest out: the highest or lowest
    row, col = np.unravel_index(int(np.nanargmax(z_m) if above else np.nanargmin(z_m)), z_m.shape)
    height = float(z_m[row, col])
    edge = high_m if above else low_m
    return Refusal(
        "height bounds",
        f"cell ({row}, {col}) at {_m(height)} m lies {_m(abs(height - edge))} m "
        f"{'above' if above else 'below'} the plausible heights {_m(low_m)} .. {_m(high_m)} m "
        f"({_cells(count)} outside)",
    )


@dataclass(frozen=True)
class Spike:
    """The known cell standing furthest beyond the range of its known 8-neighbours."""

    row: int
    col: int
    height_m: float
    excess_m: float  # how far it stands above their highest, or below their lowest
    neighbour_m: float  # that highest, or lowest, neighbour's height
    neighbours: int  # its known neighbours
    limit_m: float  # the excess a cell may have
    step_m: float  # the survey's median step between 4-adjacent known cells
    count: int  # cells beyond limit_m


def worst_spike(z_m: np.ndarray, *, floor_m: float) -> Spike | None:
    """The worst cell standing more than max(floor_m, SPIKE_STEPS x the median step) beyond
    the range of its known 8-neighbours, or None (see the module docstring).

    Parameters
    ----------
    z_m : ndarray of shape (rows, cols)
        Heights [m], NaN unknown; cells with no known neighbour are not judged. Judged
        BLOCK_ROWS rows at a time, in float32 (the worst cell's figures in float64).
    """
    if floor_m <= 0:
        raise PlausibilityError(f"floor_m must be > 0, got {floor_m!r}")
    step_m = median_step_m(z_m)
    limit_m = max(floor_m, SPIKE_STEPS * step_m)
    rows, cols = z_m.shape
    count, worst_m, worst_at = 0, -np.inf, (0, 0)
    for first in range(0, rows, BLOCK_ROWS):
        excess = _excess_m(z_m, first, min(first + BLOCK_ROWS, rows))
        beyond = int(np.count_nonzero(excess > limit_m))
        if beyond == 0:
            continue
        count += beyond
        flat = int(np.nanargmax(excess))
        if excess.flat[flat] > worst_m:
            worst_m, worst_at = float(excess.flat[flat]), (first + flat // cols, flat % cols)
    if count == 0:
        return None
    return _spike_at(z_m, *worst_at, limit_m=limit_m, step_m=step_m, count=count)


def spike_refusal(z_m: np.ndarray, *, floor_m: float) -> Refusal | None:
    """worst_spike's cell as a Refusal naming it, its neighbours and the limit, or None."""
    spike = worst_spike(z_m, floor_m=floor_m)
    if spike is None:
        return None
    above = spike.height_m > spike.neighbour_m
    return Refusal(
        "spike",
        f"cell ({spike.row}, {spike.col}) at {_m(spike.height_m)} m stands "
        f"{_m(spike.excess_m)} m {'above the highest' if above else 'below the lowest'} of its "
        f"{spike.neighbours} known neighbours ({_m(spike.neighbour_m)} m), beyond the limit of "
        f"{_m(spike.limit_m)} m (the larger of {_m(floor_m)} m and {SPIKE_STEPS:g} x the "
        f"survey's median step of {_m(spike.step_m)} m between neighbouring cells; "
        f"{_cells(spike.count)} beyond it)",
    )


def reference_coverage(z_m: np.ndarray, *, min_share: float) -> Refusal | None:
    """The refusal of a map that would become the site's reference knowing fewer than
    min_share of the site's cells (or none at all), or None."""
    if not 0 <= min_share <= 1:
        raise PlausibilityError(f"min_share must lie in 0..1, got {min_share!r}")
    known = int(np.count_nonzero(np.isfinite(z_m)))
    share = known / z_m.size if z_m.size else 0.0
    if known > 0 and share >= min_share:
        return None
    return Refusal(
        "reference coverage",
        f"the map knows {known:,} of the site's {z_m.size:,} cells ({share:.1%}), below the "
        f"{min_share:.1%} a reference must know (as a reference it would refuse every later "
        "survey for too little overlap)",
    )


def median_step_m(z_m: np.ndarray) -> float:
    """The median |dz| [m] between 4-adjacent known cells (0.0 when no two are adjacent);
    on a grid of more than MEDIAN_SAMPLE_CELLS, between those of every k-th row and along
    them to the row below."""
    stride = max(1, -(-z_m.size // MEDIAN_SAMPLE_CELLS))
    along = np.abs(np.diff(z_m[::stride].astype(np.float64), axis=1)).ravel()
    across = np.abs(z_m[1::stride].astype(np.float64) - z_m[:-1:stride]).ravel()
    steps = np.concatenate([along, across])
    steps = steps[np.isfinite(steps)]
    return float(np.median(steps)) if steps.size else 0.0


def _excess_m(z_m: np.ndarray, first: int, end: int) -> np.ndarray:
    """How far each cell of rows first..end-1 stands above the highest, or below the lowest,
    of its known 8-neighbours [m] (float32; NaN where it, or every neighbour, is unknown)."""
    rows, cols = z_m.shape
    slab = np.full((end - first + 2, cols + 2), np.nan, dtype=np.float32)
    top, bottom = max(first - 1, 0), min(end + 1, rows)
    slab[top - first + 1 : bottom - first + 1, 1:-1] = z_m[top:bottom]
    low = np.full((end - first, cols), np.inf, dtype=np.float32)
    high = np.full((end - first, cols), -np.inf, dtype=np.float32)
    for dr in (0, 1, 2):
        for dc in (0, 1, 2):
            if dr == dc == 1:
                continue
            neighbour = slab[dr : dr + end - first, dc : dc + cols]
            np.fmin(low, neighbour, out=low)
            np.fmax(high, neighbour, out=high)
    centre = slab[1:-1, 1:-1]
    with np.errstate(over="ignore", invalid="ignore"):
        excess = np.fmax(centre - high, low - centre)
    excess[np.isnan(centre) | np.isinf(low)] = np.nan
    return excess


def _spike_at(
    z_m: np.ndarray, row: int, col: int, *, limit_m: float, step_m: float, count: int
) -> Spike:
    """The Spike of cell (row, col), its figures in float64."""
    top, left = max(row - 1, 0), max(col - 1, 0)
    around = z_m[top : row + 2, left : col + 2].astype(np.float64)
    height = float(around[row - top, col - left])
    around[row - top, col - left] = np.nan
    neighbours = around[np.isfinite(around)]
    above = height - neighbours.max() >= neighbours.min() - height
    neighbour = float(neighbours.max() if above else neighbours.min())
    excess_m = abs(height - neighbour)
    return Spike(row, col, height, excess_m, neighbour, neighbours.size, limit_m, step_m, count)


def _known_range_m(z_m: np.ndarray) -> tuple[float, float] | None:
    """(lowest, highest) known height [m], or None when none is known."""
    if not np.isfinite(z_m).any():
        return None
    return float(np.nanmin(z_m)), float(np.nanmax(z_m))


def _cells(count: int) -> str:
    return f"{count:,} cell" if count == 1 else f"{count:,} cells"


def _m(value: float) -> str:
    """A height or distance [m] for a message: 3 decimals, or 2 significant digits past 1e6."""
    return f"{value:.1e}" if abs(value) >= 1e6 else f"{value:.3f}"
