import numpy as np
import pytest

from embank.fabrication.machine import MachineSpec
from embank.fabrication.mission import Mission, MissionError
from embank.fabrication.policies import PolicyError, make_policy
from embank.fabrication.site import SimSite
from embank.terrain.elevation_map import ElevationMap
from embank.terrain.parts import Part

LINE = np.array([[2.0, 7.0], [2.0, 3.0]])  # south-bound: swale east (left), ridge west


@pytest.fixture(scope="module")
def small(small_design):
    return small_design


def _run(small, policy, seed=3):
    original, design = small
    site = SimSite(original, spec=MachineSpec())
    mission = Mission(
        site, design.desired, design.part, design.design_line_xy, make_policy(policy), seed=seed
    )
    start_error = mission.mean_error_m()
    start_volume = site.ground_volume_m3()
    reports = []
    while not mission.done:
        reports.append(mission.step())
    return mission, site, start_error, start_volume, reports


@pytest.mark.parametrize("policy", ["paper", "lookahead"])
def test_small_mission_converges_and_conserves_mass(small, policy):
    mission, site, start_error, start_volume, reports = _run(small, policy)
    progress = mission.progress
    assert start_error > 0.1
    # A dig stops the planner's theta+ above the design (causes.py, cut_margin): the mean
    # error ends near that margin, not below it.
    assert progress.mean_error_m < mission.policy.theta_plus_m + 0.02
    assert progress.cycles == len([r for r in reports if r.attack_xy_m is not None])
    led = site.ledger
    # the bucket's account: every bank m3 dug is lost, dumped, or still in the bucket
    assert led.cut_bank_m3 == pytest.approx(
        led.lost_bank_m3 + led.dumped_bank_m3 + site.bucket_bank_m3, rel=1e-9
    )
    # the ground's account: relaxation conserves, strokes remove, dumps place swell x bank
    placed = led.dumped_bank_m3 * site.soil.swell_factor
    expected = start_volume - led.removed_ground_m3 + placed
    assert site.ground_volume_m3() == pytest.approx(expected, rel=1e-9)
    hours = progress.machine_hours
    assert hours["total"] == pytest.approx(sum(v for k, v in hours.items() if k != "total"))
    assert hours["dig"] > 0 and hours["dump"] > 0


def test_observed_map_is_noisy_but_close(small):
    original, design = small
    site = SimSite(original)
    mission = Mission(
        site, design.desired, design.part, design.design_line_xy, make_policy("paper"), seed=1
    )
    seen = mission.observed_map()
    assert isinstance(seen, ElevationMap) and seen.valid_mask.all()  # starts from the survey
    diff = seen.z_m - site.z_m
    assert 0.005 < np.std(diff) < 0.05


def test_set_design_keeps_the_soil(small):
    original, design = small
    site = SimSite(original)
    mission = Mission(
        site, design.desired, design.part, design.design_line_xy, make_policy("paper"), seed=1
    )
    for _ in range(3):
        mission.step()
    z_before = site.z_m.copy()
    mission.set_design(design.desired, design.part, design.design_line_xy)
    assert np.array_equal(site.z_m, z_before) and not mission.done
    with pytest.raises(MissionError, match="part"):
        mission.set_design(design.desired, np.zeros((2, 2)), design.design_line_xy)
    with pytest.raises(MissionError, match="extra_work_mask"):
        mission.set_design(
            design.desired,
            design.part,
            design.design_line_xy,
            extra_work_mask=np.zeros((2, 2), bool),
        )
    extra = design.part == Part.CREST
    mission.set_design(design.desired, design.part, design.design_line_xy, extra_work_mask=extra)
    assert (mission.dig_mask & extra).any() and not (mission.worked_mask & extra).any()
    empty = np.full(design.part.shape, Part.OUTSIDE, dtype=np.uint8)
    with pytest.raises(MissionError, match="swale or front-face"):
        mission.set_design(design.desired, empty, design.design_line_xy)


def test_unknown_policy_is_named():
    with pytest.raises(PolicyError, match="'nope'"):
        make_policy("nope")


def test_paper_policy_fills_the_bucket_over_several_strokes_without_overfilling(small):
    """strokes_per_dump > 1 with a full-bucket share of 1.0 once raised 'the bucket is full'."""
    from embank.fabrication.policies import PaperPolicy

    original, design = small
    site = SimSite(original, spec=MachineSpec())
    policy = PaperPolicy(strokes_per_dump=6, bucket_full_share=1.0)
    mission = Mission(site, design.desired, design.part, design.design_line_xy, policy, seed=1)
    reports = []
    while not mission.done and len(reports) < 15:
        reports.append(mission.step())
    assert max(r.strokes for r in reports) > 1
    capacity_bank_m3 = MachineSpec().bucket_volume_m3 / site.soil.swell_factor
    assert all(r.dug_bank_m3 - r.lost_bank_m3 <= capacity_bank_m3 + 1e-9 for r in reports)


def test_the_stand_is_where_pure_pursuit_stops_not_the_goal(small):
    from embank.fabrication.driving_path import end_pose
    from embank.fabrication.planners_excavation import PlanPoint
    from embank.fabrication.pure_pursuit import follow_path

    original, design = small
    site = SimSite(original, spec=MachineSpec())
    mission = Mission(
        site, design.desired, design.part, design.design_line_xy, make_policy("paper"), seed=0
    )
    start, spec, path = site.pose, site.spec, mission.path
    # a target beside the far end of the path, orthogonal to it at 4 m
    far = path.pose_at(path.length_m - 0.5)
    tx = far.x_m - 4.0 * np.sin(far.heading_rad)
    ty = far.y_m + 4.0 * np.cos(far.heading_rad)
    goal = end_pose(path, (tx, ty), spec, near_s_m=0.0)
    expected = follow_path(
        path.section(0.0, path.arc_length_of(goal.x_m, goal.y_m)),
        start,
        speed_m_s=spec.drive_speed_m_s,
        wheel_base_m=spec.wheel_base_m,
        max_steer_rad=spec.max_steer_rad,
    ).end_pose
    driven = mission._drive_to(PlanPoint(0, 0, tx, ty, 0.0))
    assert driven > 1.0
    assert site.pose == expected
    assert site.pose != goal  # the controller's tolerance and tracking error move the stand
