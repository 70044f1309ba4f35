"""The work zone (paper Sect. 3): the machine dumps only where it digs and measures."""

import numpy as np
import pytest

from embank.fabrication.driving_path import distance_to_path_m
from embank.fabrication.machine import MachineSpec
from embank.fabrication.mission import Mission, MissionConfig, MissionError
from embank.fabrication.policies import make_policy
from embank.fabrication.reach import dump_zone_mask, reachable_mask
from embank.fabrication.site import SimSite
from embank.terrain.frame import MapFrame
from embank.terrain.parts import Part

# One column of 0.5 m cells, y = 0.25 ... 7.75 (row r at y = 0.25 + 0.5 r); the driving
# path runs east along y = 8.0, so a cell's distance to it is 8.0 - y.
FRAME = MapFrame(0.0, 0.0, 0.5, 16, 1)
PATH = np.array([[-5.0, 8.0], [5.0, 8.0]])
SPEC = MachineSpec(reach_min_m=1.0, reach_max_m=4.5, dump_reach_max_m=6.0)


def _parts() -> np.ndarray:
    """Rows from the path: swale y in (6, 8), front face (4, 6], crest (3, 4], back face
    (1, 3], outside below."""
    _, y_m = FRAME.cell_centers()
    return np.select(
        [y_m > 6, y_m > 4, y_m > 3, y_m > 1],
        [Part.SWALE, Part.FRONT_FACE, Part.CREST, Part.BACK_FACE],
        Part.OUTSIDE,
    ).astype(np.uint8)


def _zone(zone: str, extra=None) -> np.ndarray:
    part = _parts()
    x_m, y_m = FRAME.cell_centers()
    dist = distance_to_path_m(PATH, x_m, y_m)
    reach = reachable_mask(FRAME, part, PATH, reach_max_m=SPEC.reach_max_m)
    extra = np.zeros(part.shape, dtype=bool) if extra is None else extra
    mask = dump_zone_mask(
        part,
        dist,
        reach,
        zone=zone,
        dump_parts=(Part.SWALE, Part.FRONT_FACE, Part.CREST),
        spec=SPEC,
        extra=extra,
    )
    return mask[:, 0]


def test_paper_zone_dumps_on_the_reached_crest_and_never_on_the_back_face():
    # distances 8 - y: crest cells at y = 3.75 (4.25 m, in reach) and 3.25 (4.75 m, not);
    # back face y = 1.25 ... 2.75 (5.25 to 6.75 m)
    mask = _zone("paper")
    expected = np.zeros(16, dtype=bool)
    expected[7:] = True  # y = 3.75 ... 7.75: crest in reach, front face, swale
    assert mask.tolist() == expected.tolist()


def test_dump_reach_zone_is_the_earlier_zone_with_the_back_face_out_to_the_dump_reach():
    mask = _zone("dump-reach")
    expected = np.zeros(16, dtype=bool)
    expected[4:] = True  # y = 2.25 (5.75 m) ... 7.75: back face within 6 m of the path
    assert mask.tolist() == expected.tolist()


def test_paper_zone_takes_extra_cells_only_within_the_digging_reach():
    extra = np.zeros(FRAME.shape, dtype=bool)
    extra[0:8, 0] = True  # y = 0.25 ... 3.75 (4.25 to 7.75 m)
    assert np.flatnonzero(_zone("paper", extra)).tolist() == list(range(7, 16))
    assert np.flatnonzero(_zone("dump-reach", extra)).tolist() == list(range(4, 16))


def test_unknown_work_zone_is_named():
    with pytest.raises(MissionError, match="work_zone must be one of paper, dump-reach"):
        MissionConfig(work_zone="anywhere")
    with pytest.raises(MissionError, match="got 'anywhere'"):
        _zone("anywhere")


@pytest.fixture(scope="module")
def small_paper_mission(small_design):
    original, design = small_design
    mission = Mission(
        SimSite(original),
        design.desired,
        design.part,
        design.design_line_xy,
        make_policy("paper"),
        seed=3,
    )
    reports = []
    while not mission.done:
        reports.append(mission.step())
    return mission, reports


def test_every_dump_of_the_paper_zone_lies_on_a_reached_and_measured_cell(small_paper_mission):
    mission, reports = small_paper_mission
    dumps = [r.dump_xy_m for r in reports if r.dump_xy_m is not None and not r.dump_fallback]
    assert dumps
    frame = mission.site.frame
    for x_m, y_m in dumps:
        row, col = (int(i) for i in frame.index_of(x_m, y_m))
        assert mission.reach_mask[row, col]
        assert mission.part[row, col] != Part.BACK_FACE
        dist = distance_to_path_m(mission.path.xy_m, np.array([x_m]), np.array([y_m]))[0]
        assert dist <= mission.site.spec.reach_max_m
    # the mission's dump mask is the reach mask here: no cell the machine does not measure
    assert not (mission.dump_mask & ~mission.reach_mask).any()
    placed = mission.placed_by_part_m3
    assert "back_face" not in placed
    swell = mission.site.soil.swell_factor
    assert sum(placed.values()) == pytest.approx(mission.site.ledger.dumped_bank_m3 * swell)


def test_the_cli_offers_every_work_zone():
    from embank import cmd_simulate
    from embank.fabrication.reach import WORK_ZONES

    assert cmd_simulate.WORK_ZONES == WORK_ZONES
