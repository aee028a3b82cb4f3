"""Smooth 6-DoF drone flights above a terrain, sampled at 100 Hz like Mid-Air's ground truth."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .quaternion import quat_from_euler_zyx
from .terrain import Terrain

GT_RATE_HZ = 100.0
CAMERA_RATE_HZ = 25.0
GT_PER_FRAME = int(GT_RATE_HZ / CAMERA_RATE_HZ)  # camera frame n <-> ground-truth sample 4n


@dataclass
class Flight:
    """Ground truth of one flight.

    Attributes:
        position: (N, 3) float64, body (= camera) centre in metres, world NED (north, east, down).
        attitude: (N, 4) float64, unit quaternion (w, x, y, z), body -> world.
    """

    position: np.ndarray
    attitude: np.ndarray


def smooth_signal(rng: np.random.Generator, n: int, knot_every: int, lo: float, hi: float) -> np.ndarray:
    """Random C1-smooth signal: uniform random knots every ``knot_every`` samples, Catmull-Rom between.

    Returns:
        (n,) float64 with values (approximately) in [lo, hi].
    """
    n_knots = n // knot_every + 4
    knots = rng.uniform(lo, hi, n_knots)
    s = np.arange(n) / knot_every + 1.0
    i = np.floor(s).astype(np.int64)
    f = s - i
    p0, p1, p2, p3 = knots[i - 1], knots[i], knots[i + 1], knots[i + 2]
    return 0.5 * (
        (2 * p1) + (-p0 + p2) * f + (2 * p0 - 5 * p1 + 4 * p2 - p3) * f**2 + (-p0 + 3 * p1 - 3 * p2 + p3) * f**3
    )


def _running_max(x: np.ndarray, half: int) -> np.ndarray:
    pad = np.pad(x, half, mode="edge")
    windows = np.lib.stride_tricks.sliding_window_view(pad, 2 * half + 1)
    return windows.max(axis=1)


def _gaussian_smooth(x: np.ndarray, sigma: float, half: int) -> np.ndarray:
    k = np.exp(-0.5 * (np.arange(-half, half + 1) / sigma) ** 2)
    k /= k.sum()
    return np.convolve(np.pad(x, half, mode="edge"), k, mode="valid")


def make_flight(
    rng: np.random.Generator,
    terrain: Terrain,
    n_gt: int,
    *,
    speed_mps: tuple[float, float] = (6.0, 14.0),
    agl_m: tuple[float, float] = (3.0, 20.0),
    clearance_radius_m: float = 4.0,
    heading_rate_rps: float = 0.2,
    yaw_offset_deg: float = 12.0,
) -> Flight:
    """Random smooth flight: speed, heading rate, height above ground, yaw offset, pitch, roll vary.

    The altitude follows the terrain's running maximum (over +-1.5 s and +-``clearance_radius_m``
    across the path), smoothed with a kernel shorter than the max window, so the drone is always at
    least ``agl_m[0]`` metres above every terrain point within that radius: it never crashes.

    Args:
        rng: randomness source.
        terrain: the ground to fly over.
        n_gt: number of 100 Hz samples.
        speed_mps: range of the horizontal speed (m/s).
        agl_m: range of the height above the (locally maximal) ground, metres.
        clearance_radius_m: horizontal radius over which the ground maximum is taken, metres.
        heading_rate_rps: largest turn rate of the flight path, rad/s.
        yaw_offset_deg: largest angle between the camera's heading and the flight path, degrees.

    The defaults give Mid-Air-like motion per split row (0.16 s): translation and rotation close
    to the real Mid-Air poses' (``python bench/studies/motion_statistics.py``, docs/synthetic.md); the
    first version (3-9 m/s, 0.45 rad/s, 25 deg) moved 1.6x less and turned 2.8x more per row.
    """
    dt = 1.0 / GT_RATE_HZ
    speed = smooth_signal(rng, n_gt, 250, *speed_mps)
    heading_rate = smooth_signal(rng, n_gt, 200, -heading_rate_rps, heading_rate_rps)
    heading = rng.uniform(-np.pi, np.pi) + np.cumsum(heading_rate) * dt
    start = rng.uniform(0.0, terrain.period, 2)
    north = start[0] + np.cumsum(speed * np.cos(heading)) * dt
    east = start[1] + np.cumsum(speed * np.sin(heading)) * dt

    ground = terrain.height(north, east)
    for dn, de in ((1, 0), (-1, 0), (0, 1), (0, -1), (0.7, 0.7), (-0.7, 0.7), (0.7, -0.7), (-0.7, -0.7)):
        ground = np.maximum(ground, terrain.height(north + dn * clearance_radius_m, east + de * clearance_radius_m))
    half = int(1.5 * GT_RATE_HZ)
    ground = _gaussian_smooth(_running_max(ground.astype(np.float64), half), sigma=half / 3.0, half=half)
    altitude = ground + smooth_signal(rng, n_gt, 300, *agl_m)

    yaw = heading + np.deg2rad(smooth_signal(rng, n_gt, 250, -yaw_offset_deg, yaw_offset_deg))
    pitch = np.deg2rad(smooth_signal(rng, n_gt, 250, -35.0, 0.0))
    bank = np.arctan(speed * heading_rate / 9.81)  # coordinated-turn roll
    roll = bank + np.deg2rad(smooth_signal(rng, n_gt, 150, -6.0, 6.0))

    position = np.stack([north, east, -altitude], axis=-1)
    attitude = quat_from_euler_zyx(yaw, pitch, roll)
    return Flight(position=position, attitude=attitude)
