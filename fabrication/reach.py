"""The parts the machine can reach: computed from its driving path and the arm's reach.

The paper's excavator works the swale and the front face and cannot reach the back face
(Sect. 3); the crest counts wherever the arm reaches it from the driving path. The service
and the demo, which know no driving path, keep ``embank.terrain.parts.WORKED_PARTS``.

Where it dumps is its work zone (``WORK_ZONES``). The paper's (Sect. 3: "The design is only
consisting of the swale and the front face without the back face, as the excavator cannot
reach the back face") is the cells it digs and measures: soil for the crest is dumped from
the driving path within the arm's digging reach, and none is dumped where the machine
neither reaches nor measures. The earlier zone, ``dump-reach``, also dumped on the back
face out to the dump reach; it is kept to compare against.
"""

from __future__ import annotations

import numpy as np

from embank.fabrication.driving_path import distance_to_path_m
from embank.fabrication.errors import MissionError
from embank.fabrication.machine import MachineSpec
from embank.terrain.frame import MapFrame
from embank.terrain.parts import Part

# The parts the arm may work where it reaches them; the back face stays out (Sect. 3).
REACHABLE_PARTS = (Part.SWALE, Part.FRONT_FACE, Part.CREST)
# The parts the dump planner may fill (Eq. 4's candidates before the work zone's reach).
DUMP_PARTS = (Part.SWALE, Part.FRONT_FACE, Part.CREST)
WORK_ZONES = ("paper", "dump-reach")


def reachable_mask(
    frame: MapFrame,
    part: np.ndarray,
    path_xy_m: np.ndarray,
    *,
    reach_max_m: float,
    parts: tuple[int, ...] = REACHABLE_PARTS,
) -> np.ndarray:
    """True on cells of ``parts`` within reach_max_m of the driving path (bool, (rows, cols))."""
    part = np.asarray(part)
    if part.shape != frame.shape:
        raise MissionError(f"part has shape {part.shape}, the frame {frame.shape}")
    if not reach_max_m > 0:
        raise MissionError(f"reach_max_m must be > 0, got {reach_max_m!r}")
    x_m, y_m = frame.cell_centers()
    return np.isin(part, parts) & (distance_to_path_m(path_xy_m, x_m, y_m) <= reach_max_m)


def dump_zone_mask(
    part: np.ndarray,
    path_distance_m: np.ndarray,
    reach_mask: np.ndarray,
    *,
    zone: str,
    dump_parts: tuple[int, ...],
    spec: MachineSpec,
    extra: np.ndarray,
) -> np.ndarray:
    """Cells the dump planner may choose (bool, (rows, cols)).

    part : uint8 part labels; path_distance_m : each cell's distance to the driving path;
    reach_mask : the cells the machine digs and is measured on (``reachable_mask``);
    extra : cells outside the design it may also work (finished plans, spill).

    ``paper``: cells of dump_parts inside reach_mask, and extra within reach_max_m.
    ``dump-reach``: cells of dump_parts and the back face, and extra, within
    dump_reach_max_m of the path.
    """
    if zone == "paper":
        near = path_distance_m <= spec.reach_max_m
        return (np.isin(part, dump_parts) & reach_mask) | (extra & near)
    if zone == "dump-reach":
        near = path_distance_m <= spec.dump_reach_max_m
        return (np.isin(part, (*dump_parts, Part.BACK_FACE)) | extra) & near
    raise MissionError(f"work_zone must be one of {', '.join(WORK_ZONES)}, got {zone!r}")
