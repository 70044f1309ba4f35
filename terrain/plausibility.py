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

Heights are read as float64: float32 heights near 3.4e38 overflow when subtracted.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Beyond any height on Earth: Mount Everest is 8,848.86 m above sea level (China and Nepal's
# survey of 2020), the Challenger Deep about 10,935 m below it (Greenaway et al., 2021).
EARTH_LIMIT_M = 12_000.0
# A summit in steep terrain rises about one median step above its neighbours, a rough outcrop
# a few: twenty leave room for them and for gridding noise, and still catch a lone wrong cell.
SPIKE_STEPS = 20.0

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
        raise ValueError(f"margin_m must be >= 0, got {margin_m!r}")
    if state_z_m is None or not np.isfinite(state_z_m).any():
        return -EARTH_LIMIT_M, EARTH_LIMIT_M
    known = state_z_m[np.isfinite(state_z_m)].astype(np.float64)
    low = max(float(known.min()) - margin_m, -EARTH_LIMIT_M)
    high = min(float(known.max()) + margin_m, EARTH_LIMIT_M)
    return low, high


def outside_bounds(z_m: np.ndarray, low_m: float, high_m: float) -> Refusal | None:
    """The refusal naming the known cell furthest outside [low_m, high_m], or None."""
    z = z_m.astype(np.float64)
    known = np.isfinite(z)
    beyond = np.where(known, np.maximum(z - high_m, low_m - z), 0.0)
    count = int(np.count_nonzero(beyond > 0))
    if count == 0:
        return None
    row, col = np.unravel_index(int(np.argmax(beyond)), z.shape)
    height = float(z[row, col])
    side = "above" if height > high_m else "below"
    edge = high_m if height > high_m else low_m
    return Refusal(
        "height bounds",
        f"cell ({row}, {col}) at {_m(height)} m lies {_m(abs(height - edge))} m {side} the "
        f"plausible heights {_m(low_m)} .. {_m(high_m)} m ({_cells(count)} outside)",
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
        Heights [m], NaN unknown; cells with no known neighbour are not judged.
    """
    if floor_m <= 0:
        raise ValueError(f"floor_m must be > 0, got {floor_m!r}")
    z = np.where(np.isfinite(z_m), z_m, np.nan).astype(np.float64)
    low, high, count = _neighbour_range(z)
    judged = np.isfinite(z) & (count > 0)
    above = np.where(judged, z - high, 0.0)
    below = np.where(judged, low - z, 0.0)
    excess = np.maximum(above, below)
    step_m = median_step_m(z)
    limit_m = max(floor_m, SPIKE_STEPS * step_m)
    spikes = int(np.count_nonzero(excess > limit_m))
    if spikes == 0:
        return None
    row, col = np.unravel_index(int(np.argmax(excess)), z.shape)
    is_above = above[row, col] >= below[row, col]
    return Spike(
        int(row),
        int(col),
        float(z[row, col]),
        float(excess[row, col]),
        float(high[row, col] if is_above else low[row, col]),
        int(count[row, col]),
        limit_m,
        step_m,
        spikes,
    )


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
        raise ValueError(f"min_share must lie in 0..1, got {min_share!r}")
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
    """The median |dz| [m] between 4-adjacent known cells (0.0 when no two are adjacent)."""
    z = z_m.astype(np.float64)
    steps = np.concatenate([np.abs(np.diff(z, axis=1)).ravel(), np.abs(np.diff(z, axis=0)).ravel()])
    steps = steps[np.isfinite(steps)]
    return float(np.median(steps)) if steps.size else 0.0


def _neighbour_range(z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per cell, the lowest and highest known height among its 8 neighbours (+inf and -inf
    without one) and how many are known."""
    rows, cols = z.shape
    padded = np.pad(z, 1, constant_values=np.nan)
    low = np.full(z.shape, np.inf)
    high = np.full(z.shape, -np.inf)
    count = np.zeros(z.shape, dtype=np.int64)
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            if dr == dc == 0:
                continue
            neighbour = padded[1 + dr : 1 + dr + rows, 1 + dc : 1 + dc + cols]
            low = np.fmin(low, neighbour)
            high = np.fmax(high, neighbour)
            count += np.isfinite(neighbour)
    return low, high, count


def _cells(count: int) -> str:
    return f"{count:,} cell" if count == 1 else f"{count:,} cells"


def _m(value: float) -> str:
    """A height or distance [m] for a message: 3 decimals, or 2 significant digits past 1e6."""
    return f"{value:.1e}" if abs(value) >= 1e6 else f"{value:.3f}"
