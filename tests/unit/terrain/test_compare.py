"""terrain.compare: the difference of two states and the volumes between them, exact figures."""

import numpy as np
import pytest

from embank.terrain.compare import difference
from embank.terrain.elevation_map import ElevationMap
from embank.terrain.frame import FrameError, MapFrame

FRAME = MapFrame(100.0, 200.0, 0.5, 6, 8)  # cells of 0.25 m2


def test_a_prism_placed_and_one_dug_give_their_volumes_and_the_map_of_dz():
    before = ElevationMap.filled(FRAME, 10.0)
    z = np.full(FRAME.shape, 10.0)
    z[1:3, 2:6] = 12.0  # 8 cells 2 m up: 4 m3 placed
    z[4, 0:4] = 9.5  # 4 cells 0.5 m down: 0.5 m3 gone
    after = before.with_z(z)
    d = difference(before, after)
    assert (d.cut_m3, d.fill_m3, d.net_m3) == (0.5, 4.0, 3.5)
    assert d.known_cells == 48 and d.known_area_m2 == 12.0
    assert str(d.cut_m3) == "0.5" and str(difference(before, before).cut_m3) == "0.0"
    np.testing.assert_array_equal(d.dz.z_m, (z - 10.0).astype(np.float32))
    back = difference(after, before)
    assert (back.cut_m3, back.fill_m3, back.net_m3) == (4.0, 0.5, -3.5)


def test_a_tilted_plane_against_a_flat_one_and_unknown_cells():
    flat = ElevationMap.filled(FRAME, 0.0)
    x, _ = FRAME.cell_centers()
    tilted = flat.with_z(x - 102.0)  # x of centres 100.25 .. 103.75: dz -1.75 .. 1.75
    z = flat.z_m.copy()
    z[0, :] = np.nan  # one row unknown in `from`
    d = difference(flat.with_z(z), tilted)
    # 5 known rows, each: fill 0.25 + 0.75 + 1.25 + 1.75 = 4 m, cut the same, x 0.25 m2
    assert d.fill_m3 == 5.0 and d.cut_m3 == 5.0 and d.net_m3 == 0.0
    assert d.known_cells == 40
    assert np.isnan(d.dz.z_m[0]).all() and np.isfinite(d.dz.z_m[1:]).all()
    assert d.dz.frame == FRAME


def test_the_same_state_gives_zero_and_two_grids_are_refused():
    state = ElevationMap.filled(FRAME, 3.0)
    d = difference(state, state)
    assert (d.cut_m3, d.fill_m3, d.known_cells) == (0.0, 0.0, 48)
    other = ElevationMap.filled(MapFrame(100.0, 200.0, 1.0, 6, 8), 3.0)
    with pytest.raises(FrameError, match="one grid"):
        difference(state, other)
