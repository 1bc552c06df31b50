"""Ideal footprint sensor: the true occupancy of the ground the camera sees.

Stands in for the monocular camera and its terrain classifier (thesis
sections 2.2.4 and 4.2.3) until synthetic images exist: the camera, tilted
down, sees the ground roughly 0.22–0.44 m ahead across a ≈ 30° field of view.
The footprint is sampled on a polar grid (rays across the field of view,
samples along each ray about one cell apart) and each sample reports the true
occupancy. Occlusion: along a ray, everything behind the first occupied sample
is hidden; that first occupied sample is reported. Rays are also checked
between the robot and the near edge, so a wall closer than the near range
hides the whole ray.
"""

from __future__ import annotations

import math

import numpy as np

from agora.robot_core.geometry import Pose
from agora.sim.floors import Floor


def _occupied_at(floor: Floor, x_m: np.ndarray, y_m: np.ndarray) -> np.ndarray:
    """True occupancy at world points; points outside the floor are occupied."""
    ix = np.floor(x_m / floor.cell_m).astype(np.int64)
    iy = np.floor(y_m / floor.cell_m).astype(np.int64)
    n = floor.size_cells
    inside = (ix >= 0) & (ix < n) & (iy >= 0) & (iy < n)
    result = np.ones(x_m.shape, dtype=bool)
    result[inside] = floor.occupied[iy[inside], ix[inside]]
    return result


def footprint_reading(
    floor: Floor,
    pose: Pose,
    *,
    near_m: float,
    far_m: float,
    fov_rad: float,
    sample_m: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """What the camera would report from ``pose``: ground points and their occupancy.

    near_m, far_m: range of the ground footprint from the robot centre [m].
    fov_rad: full horizontal field of view [rad].
    sample_m: spacing of samples along and across rays at far range [m]
        (default: one cell).

    Returns ``(points_robot_m, occupied)``: float32 (N, 2) points in the robot
    frame (x forward, y left) and bool (N,), after occlusion.
    """
    if not 0.0 < near_m < far_m:
        raise ValueError(f"need 0 < near_m < far_m, got {near_m}, {far_m}")
    if not 0.0 < fov_rad < math.pi:
        raise ValueError(f"fov_rad must be in (0, pi), got {fov_rad}")
    step_m = floor.cell_m if sample_m is None else float(sample_m)
    if not step_m > 0.0:
        raise ValueError(f"sample_m must be > 0, got {sample_m}")

    n_rays = max(2, int(math.ceil(fov_rad * far_m / step_m)) + 1)
    bearings_rad = np.linspace(-0.5 * fov_rad, 0.5 * fov_rad, n_rays)
    n_before = max(0, int(math.ceil(near_m / step_m)) - 1)
    before_m = step_m * np.arange(1, n_before + 1)
    before_m = before_m[before_m < near_m]
    n_seen = int(math.floor((far_m - near_m) / step_m + 1e-9)) + 1
    seen_m = near_m + step_m * np.arange(n_seen)
    ranges_m = np.concatenate([before_m, seen_m])
    in_footprint = np.concatenate([np.zeros(before_m.size, bool), np.ones(seen_m.size, bool)])

    # (rays, ranges) grids in the robot frame, then in the world frame.
    fwd_m = ranges_m[None, :] * np.cos(bearings_rad)[:, None]
    left_m = ranges_m[None, :] * np.sin(bearings_rad)[:, None]
    cos_t, sin_t = math.cos(pose.theta_rad), math.sin(pose.theta_rad)
    world_x = pose.x_m + fwd_m * cos_t - left_m * sin_t
    world_y = pose.y_m + fwd_m * sin_t + left_m * cos_t
    occupied = _occupied_at(floor, world_x, world_y)

    # Index of the first occupied sample on each ray (ranges.size if none).
    any_hit = occupied.any(axis=1)
    first_hit = np.where(any_hit, occupied.argmax(axis=1), ranges_m.size)
    visible = np.arange(ranges_m.size)[None, :] <= first_hit[:, None]
    keep = visible & in_footprint[None, :]

    points = np.stack([fwd_m[keep], left_m[keep]], axis=1).astype(np.float32)
    return points, occupied[keep]
