"""Dead reckoning with a compass (2.2.3, eq. 2.3–2.5).

The heading comes straight from the compass (a low-cost robot's heading "can be
estimated immediately with minimal error"); the location integrates the mean
calibrated displacement of the commanded move along the heading held before
the move, and its covariance grows by J C_move Jᵀ, with the compass noise
adding to the direction variance. Without a move the estimate only takes the
new compass heading.
"""

from __future__ import annotations

import math

import numpy as np

from agora.robot_core.geometry import Pose, propagate_covariance
from agora.robot_core.motion import MotionParams, Move


def move_covariance(motion: MotionParams, move: Move) -> np.ndarray:
    """[d, θ] covariance of one move, including the compass's heading noise."""
    cov = motion.move_covariance_d_theta(motion.calibration(move)).copy()
    cov[1, 1] += motion.compass_sigma_rad ** 2
    return cov


def dead_reckon(pose: Pose, cov_xy_m2: np.ndarray, move: Move | None, compass_rad: float,
                motion: MotionParams, *, contact: bool = False) -> tuple[Pose, np.ndarray]:
    """The estimate after ``move`` (None: no move) and a new compass reading.

    contact: the bumper fired during a forward move, so the body stopped somewhere
    along the way: the estimate takes half the move, with the variance of a stop
    anywhere along it (d²/12 along the heading) on top of the move's own.
    """
    if move is None:
        return Pose(pose.x_m, pose.y_m, compass_rad), cov_xy_m2
    cal = motion.calibration(move)
    distance = abs(cal.delta_fwd_m)
    cov = propagate_covariance(cov_xy_m2, distance_m=distance, heading_rad=pose.theta_rad,
                               move_cov=move_covariance(motion, move))
    if contact and move.kind == "forward":
        believed = pose.moved(forward_m=0.5 * cal.delta_fwd_m, lateral_m=0.5 * cal.delta_lat_m)
        c, s = math.cos(pose.theta_rad), math.sin(pose.theta_rad)
        along = np.array([c, s])
        cov = cov + (distance * distance / 12.0) * np.outer(along, along)
        return Pose(believed.x_m, believed.y_m, compass_rad), cov
    believed = motion.expected_pose(pose, move)
    return Pose(believed.x_m, believed.y_m, compass_rad), cov
