"""The error causes (fabrication/causes.py): each one's model against its analytic value,
with the other causes off."""

import math

import numpy as np
import pytest

from embank.fabrication.causes import CAUSES, CauseParams, ErrorCauses, PoseError
from embank.fabrication.errors import MachineError
from embank.fabrication.mapping import (
    LidarParams,
    fuse_inverse_variance,
    height_sigma_m,
    scan_fused,
)
from embank.fabrication.site import SimSite
from embank.fabrication.soil import SoilParams, Stroke, dig
from embank.terrain.elevation_map import ElevationMap
from embank.terrain.frame import MapFrame

FRAME = MapFrame(0.0, 0.0, 0.1, 60, 60)
NO_LOSS = SoilParams(loss_fraction=0.0)


def _cut(desired, stroke):
    """(cut cells, floor - desired there) of one dig from 0.3 m above the design."""
    z = desired + 0.3
    result = dig(z, z.copy(), desired, FRAME, stroke, NO_LOSS)
    cut = np.zeros(FRAME.shape, bool)
    cut[result.window] = result.touched & (result.z_m[result.window] < z[result.window])
    return cut, (result.z_m - desired)


def _stroke(**causes):
    # from (3, 5) toward the stand at (3, 0): a 1 m x 2 m strip, bucket big enough for all
    return Stroke((3.0, 5.0), (3.0, 0.0), 1.0, 2.0, 0.4, 10.0, **causes)


def test_the_cut_margin_leaves_cut_cells_above_the_design_by_theta():
    x_m, y_m = FRAME.cell_centers()
    plane = 0.2 * x_m + 0.1 * y_m
    cut, above = _cut(plane, _stroke(margin_m=0.05))
    assert cut.sum() > 150
    assert above[cut] == pytest.approx(0.05, abs=1e-12)


def test_localisation_error_shifts_the_cut_by_grad_dot_e_minus_dz():
    x_m, y_m = FRAME.cell_centers()
    plane = 0.2 * x_m + 0.1 * y_m
    cut, above = _cut(plane, _stroke(pose_dx_m=0.01, pose_dy_m=-0.02, pose_dz_m=0.015))
    # truth = estimate - e: the design there is 0.2 * 0.01 + 0.1 * (-0.02) higher, dz lower
    assert above[cut] == pytest.approx(0.2 * 0.01 - 0.1 * 0.02 - 0.015, abs=1e-9)


def test_a_boom_angle_error_raises_the_cut_by_angle_times_reach_on_flat_design():
    flat = np.zeros(FRAME.shape)
    cut, above = _cut(flat, _stroke(boom_angle_rad=0.002, pivot_z_m=2.0))
    x_m, y_m = FRAME.cell_centers()
    reach = np.hypot(x_m - 3.0, y_m - 0.0)
    assert above[cut] == pytest.approx(0.002 * reach[cut], abs=1e-9)


def test_a_boom_angle_error_on_a_face_rising_away_is_reduced_by_slope_times_pivot_height():
    x_m, y_m = FRAME.cell_centers()
    face = 0.5 * y_m  # rises 0.5 per metre of reach away from the stand at y = 0
    cut, above = _cut(face, _stroke(boom_angle_rad=0.002, pivot_z_m=2.0))
    reach = np.hypot(x_m - 3.0, y_m)
    along = 0.5 * y_m / reach
    expected = 0.002 * (reach - along * (2.0 - face))
    inner = cut & (y_m > 3.15) & (y_m < 4.85)  # away from the strip's ends (gradient rows)
    assert above[inner] == pytest.approx(expected[inner], abs=1e-9)


def test_fusing_two_measurements_gives_the_inverse_variance_mean():
    h, s = fuse_inverse_variance(
        np.array([1.0]), np.array([0.01**2]), np.array([1.02]), np.array([0.02**2]), gate_sigmas=2.5
    )
    w1, w2 = 1 / 0.01**2, 1 / 0.02**2
    assert h[0] == pytest.approx((w1 * 1.0 + w2 * 1.02) / (w1 + w2), rel=1e-12)
    assert s[0] == pytest.approx(1 / (w1 + w2), rel=1e-12)


def test_a_measurement_outside_the_gate_or_on_an_unseen_cell_replaces_the_height():
    h, s = fuse_inverse_variance(
        np.array([1.0, np.nan]),
        np.array([0.01**2, 0.01**2]),
        np.array([0.8, 0.5]),
        np.array([0.02**2, 0.02**2]),
        gate_sigmas=2.5,
    )
    assert h.tolist() == [0.8, 0.5] and s.tolist() == [0.02**2, 0.02**2]


def test_lidar_height_noise_on_flat_ground_is_the_beam_model_projected_on_the_normal():
    p = CauseParams()
    sigma = height_sigma_m(
        np.array([0.0, 8.0]),
        np.array([0.0, 0.0]),
        np.zeros(2),
        np.zeros(2),
        np.zeros(2),
        (0.0, 0.0, 3.0),
        p,
    )
    assert sigma[0] == pytest.approx(p.lidar_beam_sigma_m)  # straight down: along the beam
    r = math.hypot(8.0, 3.0)
    lateral = p.lidar_beam_constant_m + p.lidar_beam_angle_rad * r
    cos2 = (3.0 / r) ** 2
    assert sigma[1] == pytest.approx(
        math.sqrt(p.lidar_beam_sigma_m**2 * cos2 + lateral**2 * (1 - cos2)), rel=1e-12
    )


def test_lidar_noise_grows_with_incidence_on_a_face_seen_at_grazing_angle():
    p = CauseParams(lidar_beam_sigma_m=0.0)  # only the across-beam part
    args = (np.array([8.0]), np.array([0.0]), np.zeros(1), np.zeros(1))
    flat = height_sigma_m(*args, np.zeros(1), (0.0, 0.0, 3.0), p)
    steep = height_sigma_m(*args[:3], np.array([-0.7]), np.zeros(1), (0.0, 0.0, 3.0), p)
    assert steep[0] > flat[0]


def test_with_the_lidar_cause_off_a_scan_reads_the_true_ground():
    z = np.zeros(FRAME.shape)
    causes = ErrorCauses.none()
    obs, var = scan_fused(
        np.full(FRAME.shape, 0.3),
        np.full(FRAME.shape, 0.03**2),
        z,
        FRAME,
        x_m=3.0,
        y_m=3.0,
        params=LidarParams(range_m=2.0),
        causes=causes,
        pose_error=PoseError(),
        rng=np.random.default_rng(0),
    )
    seen = obs != 0.3
    assert seen.sum() > 500
    assert (obs[seen] == 0.0).all() and (var[seen] == 0.0).all()


def test_with_slide_on_no_slope_stays_above_repose_and_with_it_off_the_mound_stands():
    ground = ElevationMap(FRAME, np.zeros(FRAME.shape))
    tan_r = math.tan(math.radians(SoilParams().repose_deg))
    slopes = {}
    for slide in (True, False):
        site = SimSite(ground, causes=ErrorCauses(slide=slide))
        site.bucket_bank_m3 = 0.5  # a 0.525 m3 cone of 0.8 m radius: 0.78 m high, 44 deg
        site.dump(3.0, 3.0)
        site.relax(3.0, 3.0, 1.5)
        z = site.z_m
        slopes[slide] = (
            max(np.abs(np.diff(z, axis=0)).max(), np.abs(np.diff(z, axis=1)).max())
            / FRAME.resolution_m
        )
    assert slopes[True] <= tan_r + 0.011  # relax.py's 1 mm tolerance over 0.1 m cells
    assert slopes[False] > 1.3 * tan_r


def test_causes_switch_one_by_one_and_name_themselves():
    assert ErrorCauses().label() == "all" and ErrorCauses.none().label() == "none"
    assert ErrorCauses().without("lidar").label() == "-lidar"
    assert ErrorCauses().only("slide").label() == ",".join(f"-{c}" for c in CAUSES if c != "slide")
    with pytest.raises(MachineError, match="cause must be one of"):
        ErrorCauses().without("wind")
    with pytest.raises(MachineError, match="gnss_sigma_xy_m"):
        CauseParams(gnss_sigma_xy_m=-1.0)


def test_the_share_table_gives_each_cause_what_it_adds_over_the_sum():
    from embank.experiments.causes import table_markdown

    def run(mean):
        return {
            "mean": mean,
            "map": mean,
            "p95": 0.1,
            "hours": 6.0,
            "cut_pos": 0.5,
            "fill_neg": 0.5,
        }

    rows = {
        "all": [run(0.030), run(0.032)],
        "-tracking": [run(0.020), run(0.022)],  # adds 0.010
        "-lidar": [run(0.027), run(0.027)],  # adds 0.003 and 0.005: 0.004 +- 0.001
        "none": [run(0.008), run(0.008)],
        "+lidar": [run(0.010), run(0.012)],  # alone over none: 0.003 +- 0.001, all of it
    }
    text = table_markdown(rows, command="cmd")
    assert "| all but tracking | 0.0210 |" in text and "| +0.0100 ± 0.0000 | 71% |" in text
    assert "| +0.0040 ± 0.0010 | 29% |" in text
    assert "| only lidar | 0.0110 |" in text and "| +0.0030 ± 0.0010 | 100% |" in text
