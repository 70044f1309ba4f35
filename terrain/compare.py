"""The difference between two states of a site (two surveys, two designed surfaces): the map
of to - from and the soil moved between them.

cut = volume where `to` lies below `from` (soil gone), fill = volume where it lies above
(soil placed), net = fill - cut; a cell counts only where both heights are known.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from embank.terrain.elevation_map import ElevationMap
from embank.terrain.volumes import cut_fill_m3


@dataclass(frozen=True)
class Difference:
    """to - from on one frame, NaN where either height is unknown, and its volumes."""

    dz: ElevationMap
    cut_m3: float
    fill_m3: float
    known_cells: int

    @property
    def net_m3(self) -> float:
        """fill - cut [m3]: > 0 when `to` holds more soil than `from`."""
        return self.fill_m3 - self.cut_m3

    @property
    def known_area_m2(self) -> float:
        return self.known_cells * self.dz.frame.cell_area_m2


def difference(from_map: ElevationMap, to_map: ElevationMap) -> Difference:
    """The difference to_map - from_map (FrameError when the two lie on other grids)."""
    cut, fill = cut_fill_m3(from_map, to_map)
    dz = np.subtract(to_map.z_m, from_map.z_m, dtype=np.float64)
    return Difference(
        dz=to_map.with_z(dz),
        cut_m3=cut + 0.0,  # a cut of -0.0 (no cell lower) reads 0
        fill_m3=fill,
        known_cells=int(np.isfinite(dz).sum()),
    )
