"""Where the robot thinks it is (2.2.3): dead reckoning over the odometry, and the bumps it felt.

Each iteration the odometry of the last move and the compass heading update the pose
estimate and its location covariance, C(t+1) = C(t) + J C_move Jᵀ
(``robot_core.estimation.dead_reckon``). A bump on a forward burst marks an obstacle
just ahead, unless another robot stands there (it moves on): the navigation map and the
map the behaviours decide on carry the last ``BUMPS_KEPT`` of them.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable

import numpy as np

from agora.drivers.base import Readings
from agora.robot_core.estimation import dead_reckon
from agora.robot_core.geometry import Pose
from agora.robot_core.motion import MotionParams, Move
from agora.schemas.robot import RobotState

BUMPS_KEPT = 40
"""Places the bumper found an obstacle that a robot remembers for planning."""
ROBOT_BUMP_M = 0.3
"""A bump this near another robot's reported position was that robot."""


class Estimate:
    """One robot's pose estimate, location covariance and remembered bumps."""

    def __init__(self, motion: MotionParams) -> None:
        self.motion = motion
        self.pose = Pose(0.0, 0.0, 0.0)
        self.cov: np.ndarray = np.zeros((2, 2))
        """The location covariance [m²]: zero at the known start."""
        self.bumps: deque[tuple[float, float]] = deque(maxlen=BUMPS_KEPT)
        """Where the bumper found an obstacle its camera had not seen (the navigation map marks them)."""

    def update(self, readings: Readings, *, others: Iterable[RobotState], cell_m: float) -> None:
        """Dead-reckon the last move (its odometry) with the compass heading; remember a bump ahead."""
        odometry = readings.odometry
        move = None
        if odometry.kind == "rotate":
            move = Move.rotate(odometry.direction)
        elif odometry.kind == "forward":
            move = Move.forward(odometry.burst_us)
        self.pose, self.cov = dead_reckon(self.pose, self.cov, move, readings.compass.theta_rad, self.motion,
                                          contact=odometry.contact)
        if odometry.contact and odometry.kind == "forward":
            ahead = self.motion.body_radius_m + cell_m
            bump = (self.pose.x_m + ahead * math.cos(self.pose.theta_rad),
                    self.pose.y_m + ahead * math.sin(self.pose.theta_rad))
            # Another robot there moves on: only a bump where no robot stands is an obstacle.
            if all(math.hypot(s.pose.x_m - bump[0], s.pose.y_m - bump[1]) > ROBOT_BUMP_M for s in others):
                self.bumps.append(bump)

    def correct(self, pose: Pose, cov: np.ndarray) -> None:
        """A loop close put the robot here (5.2.3): the bumps were placed in the frame it just left."""
        self.pose, self.cov = pose, cov
        self.bumps.clear()
