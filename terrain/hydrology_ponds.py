"""Ponds: the connected patches of standing water on a filled surface, labelled once.

A WaterMap holds every pond of a surface (terrain.hydrology.filled_surface or surface_flow)
with its cells, volume, deepest point, and the wet cells' labels; ``ponds_in`` picks the
ponds above a depth and a volume that touch a mask in the time of the mask and the wet
cells, not the map: the built surface of a survey is labelled once and every design of its
site picks the ponds of its own footprint from it (design.checks).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from scipy import ndimage

from embank.terrain.errors import HydrologyError
from embank.terrain.frame import MapFrame


class Standing(Protocol):
    """A surface with its standing water: depth_m (rows, cols), NaN where unknown."""

    @property
    def frame(self) -> MapFrame: ...

    @property
    def depth_m(self) -> np.ndarray: ...


@dataclass(frozen=True)
class Pond:
    """A connected patch (8-neighbours) of standing water."""

    label: int
    cells: int
    area_m2: float
    volume_m3: float
    max_depth_m: float
    deepest_xy_m: tuple[float, float]


@dataclass(frozen=True, eq=False)
class WaterMap:
    """The ponds of a surface, labels 1..n.

    wet : (W,) int64 flat indices of the wet cells (depth > 0), ascending.
    label : (W,) int32 the pond of each wet cell.
    cells, volume_m3, max_depth_m, deepest : (n,) per pond (label k at index k - 1); deepest
        is the flat index of its deepest cell (the last in row-major order of equal ones).
    """

    frame: MapFrame
    wet: np.ndarray
    label: np.ndarray
    cells: np.ndarray
    volume_m3: np.ndarray
    max_depth_m: np.ndarray
    deepest: np.ndarray

    @property
    def count(self) -> int:
        return int(self.cells.size)

    def labels(self, keep: np.ndarray | None = None) -> np.ndarray:
        """(rows, cols) int32: each wet cell's label (only the labels in keep, if given), 0 elsewhere."""
        out = np.zeros(self.frame.rows * self.frame.cols, dtype=np.int32)
        if keep is None:
            out[self.wet] = self.label
        else:
            kept = np.zeros(self.count + 1, dtype=np.int32)
            kept[keep] = keep
            out[self.wet] = kept[self.label]
        return out.reshape(self.frame.shape)


def water_map(surface: Standing) -> WaterMap:
    """Label the standing water of a surface (8-connected patches of depth > 0)."""
    depth = np.nan_to_num(surface.depth_m)
    labels, n = ndimage.label(depth > 0, structure=np.ones((3, 3), dtype=bool))
    # per pond from its wet cells only (ndimage.maximum_position sorts every cell of the map)
    wet = np.flatnonzero(labels.ravel())
    label, wet_depth = labels.ravel()[wet].astype(np.int32), depth.ravel()[wet]
    area = surface.frame.cell_area_m2
    cells = np.bincount(label, minlength=n + 1)[1:]
    volume = np.bincount(label, weights=wet_depth, minlength=n + 1)[1:] * area
    order = np.lexsort((wet_depth, label))  # by pond, deepest last
    last = order[np.r_[label[order][1:] != label[order][:-1], True]] if n else order
    return WaterMap(surface.frame, wet, label, cells, volume, wet_depth[last], wet[last])


def ponds_in(
    water: WaterMap,
    *,
    min_depth_m: float = 0.0,
    min_volume_m3: float = 0.0,
    mask: np.ndarray | None = None,
) -> list[Pond]:
    """The ponds at least min_depth_m deep and min_volume_m3 large, deepest first.

    mask : optional (rows, cols) bool; only ponds touching it are kept.
    """
    if min_depth_m < 0:
        raise HydrologyError(f"min_depth_m must be >= 0, got {min_depth_m}")
    if min_volume_m3 < 0:
        raise HydrologyError(f"min_volume_m3 must be >= 0, got {min_volume_m3}")
    keep = (water.max_depth_m >= min_depth_m) & (water.volume_m3 >= min_volume_m3)
    if mask is not None:
        touched = np.zeros(water.count + 1, dtype=bool)
        touched[water.label[np.asarray(mask, dtype=bool).ravel()[water.wet]]] = True
        keep &= touched[1:]
    area, frame = water.frame.cell_area_m2, water.frame
    found = []
    for i in np.flatnonzero(keep):
        x, y = frame.position_of(*np.unravel_index(water.deepest[i], frame.shape))
        found.append(
            Pond(
                int(i + 1),
                int(water.cells[i]),
                float(water.cells[i] * area),
                float(water.volume_m3[i]),
                float(water.max_depth_m[i]),
                (float(x), float(y)),
            )
        )
    found.sort(key=lambda p: -p.max_depth_m)
    return found
