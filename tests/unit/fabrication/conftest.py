"""Hand-built maps for the fabrication tests."""

import numpy as np
import pytest

from embank.terrain.elevation_map import ElevationMap
from embank.terrain.frame import MapFrame


@pytest.fixture
def frame10():
    """10 x 10 cells of 1 m, origin (0, 0): cell (r, c) has centre (c + 0.5, r + 0.5)."""
    return MapFrame(0.0, 0.0, 1.0, 10, 10)


@pytest.fixture
def flat(frame10):
    return ElevationMap(frame10, np.zeros(frame10.shape))


def make_map(frame, z):
    return ElevationMap(frame, np.asarray(z, dtype=np.float64))


SMALL_LINE = np.array([[2.0, 7.0], [2.0, 3.0]])  # south-bound: swale east (left), ridge west


@pytest.fixture(scope="session")
def small_design():
    """(original, design): a 4 m balanced embankment on a gently sloping 0.1 m site."""
    from embank.fabrication.scenarios import Section, balanced_design, frame_around, sloping_site

    frame = frame_around(SMALL_LINE, margin_m=5.0, resolution_m=0.1)
    original = sloping_site(frame, slope_x=0.0, slope_y=0.02)
    sec = Section(swale_width_m=1.5, swale_depth_m=0.3, crest_height_m=0.3, crest_width_m=0.3)
    return original, balanced_design(original, SMALL_LINE, sec, swell_factor=1.05)
