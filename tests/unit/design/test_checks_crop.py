"""The design checks route the water over the footprint and the catchment that drains into
it, not the whole map: on a site 16 times the area of the site cropped around the design,
with ponds of its own far from the design, the report is the same, field for field, and
says which block of the map it covered."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from embank.design.checks import design_checks
from embank.design.revision import compute_revision
from embank.design.spec import parse_spec
from embank.terrain.elevation_map import ElevationMap
from embank.terrain.frame import MapFrame
from embank.terrain.hydrology import catchment_flow, surface_flow
from embank.terrain.parts import Part
from tests.support.swale_specs import swale_spec

RES_M, ROWS, COLS = 0.2, 60, 120  # the cropped site: 24 m x 12 m
RIDGE_X_M = 17.0  # the ground falls 2 % west of it and 2 % east of it

# heading west, down the slope: the swale (on the left, south) drains to the west edge
SPEC = swale_spec([[14.0, 5.0], [3.0, 5.0]])


def ridge_site(rows: int, cols: int, *, pits: bool) -> ElevationMap:
    """The ridge ground on rows x cols cells from the origin; pits: two 0.3 m deep bowls far
    north and far east of the design (both outside the cropped site)."""
    frame = MapFrame(0.0, 0.0, RES_M, rows, cols)

    def ground(x, y):
        z = 100.0 - 0.02 * np.abs(x - RIDGE_X_M)
        if pits:
            for px, py in ((60.0, 30.0), (10.0, 40.0)):
                r = np.hypot(x - px, y - py)
                z = z - np.where(r < 3.0, 0.3 * (1.0 - r / 3.0), 0.0)
        return z

    return ElevationMap.from_function(frame, ground)


def embedded(big: ElevationMap, small: np.ndarray) -> np.ndarray:
    """The big map's heights with the cropped site's heights in its south-west corner."""
    z = big.z_m.copy()
    z[:ROWS, :COLS] = small
    return z


@pytest.fixture(scope="module")
def sites():
    """(the revision on the cropped site, the same revision on the 16x site, the built
    surfaces of both)."""
    small = ridge_site(ROWS, COLS, pits=False)
    revision = compute_revision(SPEC, small, small)
    big = ridge_site(4 * ROWS, 4 * COLS, pits=True)
    part = np.zeros(big.frame.shape, dtype=np.uint8)
    part[:ROWS, :COLS] = revision.part
    on_big = replace(revision, desired=big.with_z(embedded(big, revision.desired.z_m)), part=part)
    built_small = small.with_z(small.z_m - 0.01)
    built_big = big.with_z(embedded(big, built_small.z_m))
    return revision, on_big, built_small, built_big


def test_the_report_on_a_site_16_times_larger_is_the_report_on_the_cropped_site(sites):
    revision, on_big, built_small, built_big = sites
    spec = parse_spec(SPEC)
    assert on_big.desired.frame.rows * on_big.desired.frame.cols == 16 * ROWS * COLS
    cropped = design_checks(spec, revision, current=built_small).report
    whole = design_checks(spec, on_big, current=built_big).report
    assert whole.keys() == cropped.keys()
    for field in cropped:
        assert whole[field] == cropped[field], field
    # the report says what it covered: the footprint and the ground up to the ridge (17 m)
    # that drains into it, guessed on blocks of 8 x 8 cells and checked, the blocks' 1.6 m
    # steps showing; a fraction of the cropped site
    assert cropped["covered"] == {
        "min_x_m": 0.0,
        "min_y_m": 0.0,
        "max_x_m": 19.2,
        "max_y_m": 9.6,
        "cells": 4608,
        "area_m2": pytest.approx(4608 * RES_M**2),
    }
    # the swale's water leaves the site at its west edge
    swale = cropped["swale"]
    assert swale["direction"] == "towards the end of the line"
    assert swale["discharge"]["outlet"] == {"x_m": 0.5 * RES_M, "y_m": 3.7}
    # the big site holds water of its own, which the whole map's flow would report
    standing = np.nansum(surface_flow(on_big.desired).depth_m) * RES_M**2
    assert standing > 1.0 and cropped["site"]["standing_water_m3"] < standing - 1.0


def test_the_catchment_block_grows_up_the_slope_to_the_ridge():
    """On the ridge ground a target west of the ridge drains everything between it and the
    ridge: the block reaches past the ridge, and no further than it needs to."""
    site = ridge_site(ROWS, COLS, pits=False)
    target = np.zeros(site.frame.shape, dtype=bool)
    target[20:30, 10:20] = True  # x 2-4 m, y 4-6 m
    (rows, cols), flow = catchment_flow(site, target, margin_cells=4)
    last_west = int(RIDGE_X_M / RES_M) - 1  # col 84 (x 16.9 m) drains west, col 85 east
    # the blocks of 8 x 8 cells of the target (rows 16-32, cols 8-24) and of the ground up
    # to the ridge (cols 80-88), and the margin of 4 cells: nothing drains in from beyond
    assert (rows, cols) == (slice(12, 36), slice(4, 92))
    assert flow.frame.shape == (24, 88)
    # every cell from the target's east column (19) to the ridge drains through that column
    inflow = flow.accumulation_cells[20 - 12 : 30 - 12, 19 - 4]
    assert np.all(inflow == last_west - 19 + 1)


def test_an_empty_target_takes_the_whole_map():
    site = ridge_site(10, 12, pits=False)
    window, flow = catchment_flow(site, np.zeros((10, 12), dtype=bool))
    assert window == (slice(0, 10), slice(0, 12)) and flow.frame.shape == (10, 12)
    with pytest.raises(ValueError, match="target has shape"):
        catchment_flow(site, np.zeros((3, 3), dtype=bool))


def test_the_footprint_is_inside_the_covered_block(sites):
    revision, *_ = sites
    footprint = revision.part != Part.OUTSIDE
    (rows, cols), _ = catchment_flow(revision.desired, footprint)
    assert footprint[rows, cols].sum() == footprint.sum()
