import json

import numpy as np
import pytest

from embank.examples import example_spec
from embank.experiments import run as ex
from embank.terrain.soils import SOILS


def _corner_doc():
    return json.loads((ex.EXAMPLES / "corner.json").read_text())


def _plans():
    original = ex.corner_site()
    return original, ex._plans_heights(_corner_doc(), original)


def test_simulated_soil_is_the_specs_soil_from_the_soil_table():
    # The examples name no soil type: the table's default, clay, at its 35 deg repose.
    clay = ex.site_soil(example_spec("s-curve-paper.json"))
    assert clay.soil is SOILS["clay"] and clay.repose_deg == 35.0
    assert "Angle of repose" in clay.soil.source
    doc = example_spec("s-curve-paper.json")
    doc["soil"] = {"type": "sand", "swell_factor": 1.2, "max_slope_deg": 40.0}
    doc["stability"] = {"refuse_below": 0.0}  # the 33.7 deg face does not stand in sand
    sand = ex.site_soil(doc)
    assert (sand.soil.key, sand.repose_deg, sand.swell_factor) == ("sand", 34.0, 1.2)


def test_corner_plans_are_the_examples_meshes_sharing_only_the_mitre():
    original, (one, two) = _plans()
    both = ~np.isnan(one) & ~np.isnan(two)
    x_m, y_m = original.frame.cell_centers()
    # Face 1 is the eastern leg, face 2 the northern one; they meet on the mitre y - 12 = x - 14.
    assert both.sum() < 0.02 * (~np.isnan(two)).sum()
    assert np.abs((y_m[both] - 12.0) - (x_m[both] - 14.0)).max() <= 0.15
    assert np.nanmax(one) - 449.8 == np.nanmax(two) - 449.8


def test_truck_piles_keep_the_plans_soil_on_the_plan():
    original, (one, _) = _plans()
    area = original.frame.cell_area_m2
    need_m3 = float(np.nansum(one - original.z_m) * area)
    for seed in (3, 4):
        piles = ex.truck_piles(
            original, one, seed=seed, soil=ex.site_soil(_corner_doc(), base_dir=ex.EXAMPLES)
        )
        dz = piles.z_m.astype(np.float64) - original.z_m
        off_plan_m3 = float(dz[np.isnan(one)].sum() * area)
        # 3 % more than the plan needs is brought; less than that slides off the plan.
        assert abs(dz.sum() * area - 1.03 * need_m3) <= 1e-3 * need_m3
        assert off_plan_m3 < 0.03 * need_m3


def _s_curve_unscanned_survey(seed: int) -> np.ndarray:
    """The machine's starting map on cells beyond its LiDAR's range: the drone survey alone."""
    mission = ex.s_curve("paper", seed, max_cycles=0).mission
    x_m, y_m = mission.site.frame.cell_centers()
    pose = mission.site.pose
    far = np.hypot(x_m - pose.x_m, y_m - pose.y_m) > mission.site.lidar.range_m + 0.5
    assert far.sum() > 1000
    return mission.observed_map().z_m[far] - mission.site.z_m[far]


def test_s_curve_survey_noise_is_the_seeds_own():
    first, again, other = (_s_curve_unscanned_survey(s) for s in (11, 11, 12))
    assert np.array_equal(first, again)
    assert not np.allclose(first, other)
    assert np.std(first) == pytest.approx(0.03, rel=0.1)  # LidarParams.sigma_m


def test_experiments_run_in_the_papers_work_zone_unless_told():
    assert ex.s_curve("paper", 0, max_cycles=0).mission.config.work_zone == "paper"
    earlier = ex.s_curve("paper", 0, max_cycles=0, work_zone="dump-reach").mission
    assert earlier.config.work_zone == "dump-reach"
    assert (earlier.dump_mask & (earlier.part == 4)).any()  # the back face, as before
