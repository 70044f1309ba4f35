"""The map the machine sees: its roof LiDARs with noise and occlusion, fused over scans,
plus the bucket's trace (paper Sect. 2.3, item 3: proprioceptive bucket tracing).

Cells within range and in line of sight of the sensor get a noisy measurement fused into
the map; cells hidden behind the embankment (or out of range) keep their stale value.

The machine also knows what it did itself (Sect. 2.3, item 3: the excavation map fuses
proprioceptive sensing): the cells its bucket passed take the traced height, and each dump
enters the map as the mound the machine's own soil model predicts (the bucket's bank m3 x
swell at the dump spot, relaxed to the angle of repose) until a scan of those cells
replaces it. Without this, dump cells hidden behind the embankment stay stale and the map
reads low where the machine has put soil.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from embank.fabrication.causes import CauseParams, ErrorCauses, PoseError
from embank.fabrication.errors import MappingError
from embank.fabrication.relax import relax_around
from embank.fabrication.soil import SoilParams, dump, window_around
from embank.terrain.frame import MapFrame


@dataclass(frozen=True)
class LidarParams:
    """VLP-16 class sensors on the cabin roof; see docs/fabrication.md for sources."""

    sigma_m: float = 0.03  # per-measurement height noise ("a few cm")
    fusion_gain: float = 0.5  # weight of a new scan in the fused map
    sensor_height_m: float = 3.2  # roof height above the ground under the machine
    range_m: float = 10.0
    ray_step_m: float = 0.2  # spacing of the terrain samples along the longest ray
    occlusion_margin_m: float = 0.03
    bucket_trace_sigma_m: float = 0.01

    def __post_init__(self) -> None:
        if not self.sigma_m >= 0:
            raise MappingError(f"sigma_m must be >= 0, got {self.sigma_m!r}")
        if not 0 < self.fusion_gain <= 1:
            raise MappingError(f"fusion_gain must lie in (0, 1], got {self.fusion_gain!r}")
        if not self.range_m > 0 or not self.ray_step_m > 0:
            raise MappingError("range_m and ray_step_m must be > 0")


def visible_mask(z_m: np.ndarray, frame: MapFrame, *, x_m: float, y_m: float, params: LidarParams):
    """(window, mask): cells in range whose top the sensor at (x, y) sees over the terrain."""
    win = window_around(frame, x_m, y_m, params.range_m)
    z = z_m[win]
    rows = np.arange(win[0].start, win[0].stop)
    cols = np.arange(win[1].start, win[1].stop)
    cx, cy = frame.position_of(rows[:, None], cols[None, :])
    in_range = np.hypot(cx - x_m, cy - y_m) <= params.range_m
    r0, c0 = frame.index_of(x_m, y_m)
    if int(r0) < 0:
        return win, np.zeros(z.shape, dtype=bool)
    h_s = z_m[int(r0), int(c0)] + params.sensor_height_m
    sr, sc = int(r0) - win[0].start, int(c0) - win[1].start
    # Line of sight is traced to every second cell per axis and shared by its 2 x 2 block:
    # occlusion edges are blurred by one cell (0.1 m), four times fewer rays.
    coarse = np.zeros(z.shape, dtype=bool)
    coarse[::2, ::2] = in_range[::2, ::2]
    rr, cc = np.nonzero(coarse)
    samples = max(2, int(np.ceil(params.range_m / params.ray_step_m)))
    t = (np.arange(1, samples) / samples)[:, None]
    sample_r = np.rint(sr + t * (rr - sr)).astype(np.int64)
    sample_c = np.rint(sc + t * (cc - sc)).astype(np.int64)
    sample_r = np.clip(sample_r, 0, z.shape[0] - 1)
    sample_c = np.clip(sample_c, 0, z.shape[1] - 1)
    ray_h = h_s + t * (z[rr, cc] - h_s)
    blocked = (z[sample_r, sample_c] > ray_h + params.occlusion_margin_m).any(axis=0)
    seen = np.zeros(z.shape, dtype=bool)
    seen[rr[~blocked], cc[~blocked]] = True
    block = np.repeat(np.repeat(seen[::2, ::2], 2, axis=0), 2, axis=1)
    return win, block[: z.shape[0], : z.shape[1]] & in_range


def scan(
    observed_m: np.ndarray,
    z_true_m: np.ndarray,
    frame: MapFrame,
    *,
    x_m: float,
    y_m: float,
    params: LidarParams,
    rng: np.random.Generator,
):
    """Fuse one LiDAR scan from (x, y) into the observed map; a new array (NaN = never seen)."""
    win, mask = visible_mask(z_true_m, frame, x_m=x_m, y_m=y_m, params=params)
    out = np.array(observed_m, dtype=np.float64)
    block = out[win]
    truth = z_true_m[win]
    meas = truth + rng.normal(0.0, params.sigma_m, size=truth.shape)
    fused = np.where(np.isnan(block), meas, block + params.fusion_gain * (meas - block))
    block[mask] = fused[mask]
    out[win] = block
    return out


def height_sigma_m(
    x_m: np.ndarray,
    y_m: np.ndarray,
    z_m: np.ndarray,
    grad_x: np.ndarray,
    grad_y: np.ndarray,
    sensor_xyz_m: tuple[float, float, float],
    params: CauseParams,
) -> np.ndarray:
    """Standard deviation of one LiDAR return's height error against the surface [m].

    elevation_mapping's laser model (Pomerleau et al. 2012): sigma_b along the beam, and
    sigma_l = beam_constant + beam_angle x range across it. A displacement d of the point
    misses the surface z(x, y) by n . d with n = (-gx, -gy, 1); over the beam axis u and
    the two axes across it the variance is sigma_b^2 (n.u)^2 + sigma_l^2 (|n|^2 - (n.u)^2):
    the across-beam part grows with range and with the incidence on the surface.
    """
    sx, sy, sz = sensor_xyz_m
    dx, dy, dz = x_m - sx, y_m - sy, z_m - sz
    rng_m = np.maximum(np.sqrt(dx * dx + dy * dy + dz * dz), 1e-9)
    n_dot_u = (-grad_x * dx - grad_y * dy + dz) / rng_m
    n2 = grad_x * grad_x + grad_y * grad_y + 1.0
    lateral = params.lidar_beam_constant_m + params.lidar_beam_angle_rad * rng_m
    var = params.lidar_beam_sigma_m**2 * n_dot_u**2 + lateral**2 * (n2 - n_dot_u**2)
    return np.sqrt(np.maximum(var, 0.0))


def fuse_inverse_variance(
    height_m: np.ndarray,
    variance_m2: np.ndarray,
    measured_m: np.ndarray,
    measured_variance_m2: np.ndarray,
    *,
    gate_sigmas: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Per-cell fusion of a measurement into a height and its variance; new arrays.

    Inside the gate the Kalman update of grid_map's elevation_mapping:
    h = (s_m h + s h_m) / (s + s_m), s = s s_m / (s + s_m). A cell never seen (NaN), or a
    measurement further than gate_sigmas x sqrt(s + s_m) from it (the ground changed:
    dug, dumped on, slid), takes the measurement and its variance.
    """
    h = np.asarray(height_m, dtype=np.float64)
    s = np.asarray(variance_m2, dtype=np.float64)
    m = np.asarray(measured_m, dtype=np.float64)
    sm = np.asarray(measured_variance_m2, dtype=np.float64)
    total = s + sm
    with np.errstate(invalid="ignore", divide="ignore"):
        outside = np.abs(m - h) > gate_sigmas * np.sqrt(total)
        take = np.isnan(h) | outside | (sm <= 0.0)
        fused_h = np.where(total > 0, (sm * h + s * m) / total, m)
        fused_s = np.where(total > 0, s * sm / total, 0.0)
    return np.where(take, m, fused_h), np.where(take, sm, fused_s)


def scan_fused(
    observed_m: np.ndarray,
    variance_m2: np.ndarray,
    z_true_m: np.ndarray,
    frame: MapFrame,
    *,
    x_m: float,
    y_m: float,
    params: LidarParams,
    causes: ErrorCauses,
    pose_error: PoseError,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """One scan from (x, y) fused by inverse variance; new (heights, variances) arrays.

    Each visible cell gets one return whose noise follows ``height_sigma_m`` (zero with
    the lidar cause off). The stand's localisation error registers the scan: the point
    at q is the ground at q - e_xy, raised by e_z: z(q) - grad z . e_xy + e_z; its
    variance adds the pose's (sigma_z^2 + |grad z|^2 sigma_xy^2), as elevation_mapping
    adds the robot pose covariance.
    """
    win, mask = visible_mask(z_true_m, frame, x_m=x_m, y_m=y_m, params=params)
    out = np.array(observed_m, dtype=np.float64)
    var = np.array(variance_m2, dtype=np.float64)
    if not mask.any():
        return out, var
    truth = z_true_m[win]
    gy, gx = np.gradient(truth, frame.resolution_m)
    rows = np.arange(win[0].start, win[0].stop)
    cols = np.arange(win[1].start, win[1].stop)
    cx, cy = frame.position_of(rows[:, None], cols[None, :])
    r0, c0 = frame.index_of(x_m, y_m)
    sensor = (x_m, y_m, float(z_true_m[int(r0), int(c0)]) + params.sensor_height_m)
    p = causes.params
    sigma = (
        height_sigma_m(cx, cy, truth, gx, gy, sensor, p) if causes.lidar else np.zeros(truth.shape)
    )
    meas_var = sigma**2
    meas = truth + sigma * rng.standard_normal(truth.shape)
    if causes.localisation:
        meas = meas - gx * pose_error.dx_m - gy * pose_error.dy_m + pose_error.dz_m
        meas_var = meas_var + p.gnss_sigma_z_m**2 + (gx * gx + gy * gy) * p.gnss_sigma_xy_m**2
    h, s = fuse_inverse_variance(out[win], var[win], meas, meas_var, gate_sigmas=p.gate_sigmas)
    block_h, block_s = out[win], var[win]
    block_h[mask], block_s[mask] = h[mask], s[mask]
    out[win], var[win] = block_h, block_s
    return out, var


def trace_bucket(
    observed_m: np.ndarray,
    z_true_m: np.ndarray,
    window,
    touched: np.ndarray,
    *,
    params: LidarParams,
    rng: np.random.Generator,
):
    """Cells the bucket passed take the true height plus the small tracing noise."""
    out = np.array(observed_m, dtype=np.float64)
    block = out[window]
    truth = z_true_m[window]
    noise = rng.normal(0.0, params.bucket_trace_sigma_m, size=truth.shape)
    block[touched] = (truth + noise)[touched]
    out[window] = block
    return out


def fuse_dump(
    observed_m: np.ndarray,
    frame: MapFrame,
    *,
    x_m: float,
    y_m: float,
    bucket_bank_m3: float,
    soil: SoilParams,
    relax_radius_m: float,
    relax: bool = True,
) -> np.ndarray:
    """The machine's forward model of its own dump, fused into its map; a new array.

    The same mound the soil model places (``soil.dump``: swell x bucket_bank_m3 as a cone
    at (x, y)) is added to the observed heights and relaxed to the angle of repose on the
    same window the simulator relaxes (``relax_around`` with relax_radius_m). Relaxation
    conserves sum(z), so the map's volume over that window grows by exactly the placed
    m3. The prediction stays until a scan of those cells replaces it.

    Parameters
    ----------
    observed_m : float64 ndarray (rows, cols), the machine's map (no NaN in the window).
    bucket_bank_m3 : bank m3 the bucket empties.
    """
    out, _ = dump(observed_m, frame, x_m=x_m, y_m=y_m, bucket_bank_m3=bucket_bank_m3, params=soil)
    if not relax:  # the slide cause is off: the machine's model keeps the mound as placed
        return out
    return relax_around(out, frame, x_m=x_m, y_m=y_m, radius_m=relax_radius_m, params=soil)
