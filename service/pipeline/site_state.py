"""The site's fused state: the newest known height of every cell, and which survey set it.

A survey may know only part of the site (an excavator's robot-centric window, a drone flight
over one corner); its unknown cells (NaN) say nothing. Fusing it onto the state::

    cell known in the survey, and the survey taken no earlier than the cell's height
        -> the survey's height; the cell's provenance becomes the survey (id and taken_at)
    otherwise
        -> the state keeps the last known height and its provenance

so an older survey uploaded late never overwrites newer heights. Provenance id 0 marks a
cell no survey ever knew (its height is NaN). Pure numpy on arrays of one grid.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from embank.terrain.elevation_map import ElevationMap

NEVER_KNOWN = 0


@dataclass(frozen=True, eq=False)
class FusedState:
    """Heights of the site and their provenance, all of shape (rows, cols).

    elevation : the fused heights [m] (NaN: no survey knew the cell).
    survey_id : int32 id of the survey that set each cell (NEVER_KNOWN = 0).
    taken_s : float64 taken_at of that survey [s since the epoch] (-inf where never known).
    """

    elevation: ElevationMap
    survey_id: np.ndarray
    taken_s: np.ndarray


@dataclass(frozen=True)
class Overlap:
    """How a survey compares with the state over the cells both know."""

    survey_cells: int  # cells the survey knows
    overlap_cells: int  # of those, cells the state knows too
    overlap_share: float  # overlap_cells / survey_cells (0.0 when the survey knows none)
    median_abs_dz_m: float | None  # median |survey - state| over the overlap (None: no overlap)


def first_state(survey: ElevationMap, survey_id: int, taken_s: float) -> FusedState:
    """The state of a site whose first survey (or new reference) this is."""
    known = ~np.isnan(survey.z_m)
    ids = np.where(known, np.int32(survey_id), np.int32(NEVER_KNOWN)).astype(np.int32)
    return FusedState(survey, ids, np.where(known, float(taken_s), -np.inf))


def fuse_survey(
    state: FusedState, survey: ElevationMap, survey_id: int, taken_s: float
) -> FusedState:
    """The state after survey (on the state's grid): see the module docstring."""
    if not survey.frame.same_grid(state.elevation.frame):
        raise ValueError("the survey must lie on the state's grid (place it on the site first)")
    newer = ~np.isnan(survey.z_m) & (state.taken_s <= taken_s)
    z = np.where(newer, survey.z_m, state.elevation.z_m).astype(np.float32)
    ids = np.where(newer, np.int32(survey_id), state.survey_id).astype(np.int32)
    taken = np.where(newer, float(taken_s), state.taken_s)
    return FusedState(state.elevation.with_z(z), ids, taken)


def overlap_of(state_z_m: np.ndarray, survey_z_m: np.ndarray) -> Overlap:
    """The survey's known cells, those the state knows too, and the median |dz| over them.

    Parameters
    ----------
    state_z_m, survey_z_m : ndarray of shape (rows, cols)
        Heights [m] of the fused state and of the survey on the same grid, NaN unknown.
    """
    if state_z_m.shape != survey_z_m.shape:
        raise ValueError(f"shapes differ: state {state_z_m.shape}, survey {survey_z_m.shape}")
    survey_known = ~np.isnan(survey_z_m)
    both = survey_known & ~np.isnan(state_z_m)
    survey_cells = int(np.count_nonzero(survey_known))
    overlap_cells = int(np.count_nonzero(both))
    share = overlap_cells / survey_cells if survey_cells else 0.0
    if overlap_cells == 0:
        return Overlap(survey_cells, 0, share, None)
    dz = np.abs(survey_z_m[both].astype(np.float64) - state_z_m[both].astype(np.float64))
    return Overlap(survey_cells, overlap_cells, share, float(np.median(dz)))


def taken_of_cells(survey_id: np.ndarray, taken_s_by_id: dict[int, float]) -> np.ndarray:
    """Per cell, the taken_at [s] of the survey that set it (-inf where never known).

    taken_s_by_id must hold every id in survey_id other than NEVER_KNOWN.
    """
    ids = np.array(sorted(taken_s_by_id), dtype=np.int64)
    times = np.array([taken_s_by_id[i] for i in ids], dtype=np.float64)
    out = np.full(survey_id.shape, -np.inf)
    known = survey_id != NEVER_KNOWN
    if ids.size:
        at = np.searchsorted(ids, survey_id[known])
        at = np.minimum(at, ids.size - 1)
        if not np.array_equal(ids[at], survey_id[known]):
            raise ValueError("taken_s_by_id lacks a survey id of the state")
        out[known] = times[at]
    elif known.any():
        raise ValueError("taken_s_by_id lacks a survey id of the state")
    return out
