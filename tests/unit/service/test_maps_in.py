"""Putting an uploaded map on the site grid: same grid, resampling, CRS rules."""

from __future__ import annotations

import numpy as np
import pytest

from embank.service.errors import MapRejected
from embank.service.ingest.maps_in import decode_survey, place_on_site
from embank.terrain.elevation_map import ElevationMap
from embank.terrain.frame import MapFrame

SITE = MapFrame(0.0, 0.0, 1.0, 2, 2)


def test_a_map_on_the_site_grid_is_taken_as_it_is():
    z = np.array([[1, 2], [3, np.nan]], np.float32)
    placed, reprojected = place_on_site(ElevationMap(SITE, z), SITE)
    assert reprojected is None and np.array_equal(placed.z_m, z, equal_nan=True)


def test_a_finer_map_is_resampled_at_the_site_cell_centres():
    fine = MapFrame(0.0, 0.0, 0.5, 4, 4)
    elevation = ElevationMap.from_function(fine, lambda x, y: 2.0 * x + 0 * y)  # z = 2x
    placed, _ = place_on_site(elevation, SITE)
    # Site centres at x = 0.5, 1.5: bilinear between the fine centres gives 2x exactly.
    np.testing.assert_allclose(placed.z_m, [[1.0, 3.0], [1.0, 3.0]], atol=1e-6)


def test_a_map_without_crs_is_taken_in_the_site_crs():
    site = MapFrame(0.0, 0.0, 1.0, 2, 2, "EPSG:2056")
    placed, reprojected = place_on_site(ElevationMap.filled(SITE, 5.0), site)
    assert reprojected is None and placed.frame.crs == "EPSG:2056"


def test_a_site_without_crs_refuses_a_map_with_one():
    with pytest.raises(MapRejected, match="site has no CRS"):
        place_on_site(ElevationMap.filled(MapFrame(0, 0, 1, 2, 2, "EPSG:2056"), 5.0), SITE)


def test_an_empty_body_is_refused():
    with pytest.raises(MapRejected, match="empty"):
        decode_survey(b"", "npy", SITE, max_cells=100)
