"""Robots seeing robots with the ideal sensor (5.2.1, as a noisy observation).

With ``--sensor ideal`` no images exist, so the world decides what the camera
would show: another robot is in view when some of its body lies in the
camera's field of view and range and no obstacle stands between the two. The
observation is the true relative pose plus the relative-localisation noise the
thesis measured for its vision pipeline (the robot file's
``[relative_localisation]``), drawn from the observer's own generator.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from agora.robot_core.geometry import Pose
from agora.robot_core.loop_closing import noisy_relative_observation, relative_pose
from agora.robot_core.motion import MotionParams
from agora.schemas.robot import RobotSighting
from agora.sim.floors import Floor


def in_view(relative: Pose, motion: MotionParams) -> bool:
    """Whether a robot at ``relative`` (observer frame) shows in the camera's footprint."""
    radius = motion.body_radius_m
    distance = math.hypot(relative.x_m, relative.y_m)
    if relative.x_m <= 0.0 or not motion.camera_near_m - radius <= distance <= motion.camera_far_m + radius:
        return False
    bearing = abs(math.atan2(relative.y_m, relative.x_m))
    return bearing <= 0.5 * motion.camera_fov_rad + math.atan2(radius, distance)


def line_of_sight(floor: Floor, a: Pose, b: Pose, *, stop_short_m: float) -> bool:
    """No occupied cell on the segment from ``a`` to ``b``, up to ``stop_short_m`` before ``b``."""
    length = math.hypot(b.x_m - a.x_m, b.y_m - a.y_m) - stop_short_m
    if length <= 0.0:
        return True
    steps = max(2, int(math.ceil(length / (0.5 * floor.cell_m))))
    t = np.linspace(0.0, length, steps) / (length + stop_short_m)
    x = a.x_m + t * (b.x_m - a.x_m)
    y = a.y_m + t * (b.y_m - a.y_m)
    ix = np.floor(x / floor.cell_m).astype(np.int64)
    iy = np.floor(y / floor.cell_m).astype(np.int64)
    n = floor.size_cells
    if ((ix < 0) | (ix >= n) | (iy < 0) | (iy >= n)).any():
        return False
    return not bool(floor.occupied[iy, ix].any())


def visible(floor: Floor, observer: Pose, others: Mapping[str, Pose], *, motion: MotionParams) -> list[str]:
    """The other robots truly in the observer's view, in robot-id order (no noise drawn)."""
    return [rid for rid in sorted(others)
            if in_view(relative_pose(observer, others[rid]), motion)
            and line_of_sight(floor, observer, others[rid], stop_short_m=motion.body_radius_m)]


def sightings(floor: Floor, observer: Pose, others: Mapping[str, Pose], *, motion: MotionParams,
              relative_cov_m2: np.ndarray, rng: np.random.Generator) -> list[RobotSighting]:
    """The other robots the observer's camera shows, in robot-id order, with noise."""
    seen = []
    for rid in sorted(others):
        relative = relative_pose(observer, others[rid])
        if not in_view(relative, motion):
            continue
        if not line_of_sight(floor, observer, others[rid], stop_short_m=motion.body_radius_m):
            continue
        noisy = noisy_relative_observation(relative, relative_cov_m2, rng)
        seen.append(RobotSighting(rid=rid, x_m=noisy.x_m, y_m=noisy.y_m, theta_rad=noisy.theta_rad))
    return seen
