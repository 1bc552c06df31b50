"""Where the robot thinks it is (agents/robot/estimate.py): dead reckoning and the bumps it remembers."""

from __future__ import annotations

import numpy as np

from agora.agents.robot.estimate import BUMPS_KEPT, Estimate
from agora.drivers.base import Readings
from agora.robot_core.geometry import Pose
from agora.robot_core.motion import default_robot_file, parse_robot_file
from agora.schemas.common import PoseData
from agora.schemas.robot import CompassReading, OdometryReading, RobotState

MOTION = parse_robot_file(default_robot_file().read_text(encoding="utf-8"))


def _forward(*, contact: bool) -> Readings:
    return Readings(scan=None, compass=CompassReading(rid="r1", tick=1, theta_rad=0.0),
                    odometry=OdometryReading(rid="r1", tick=1, kind="forward", direction=0,
                                             burst_us=MOTION.max_burst_us, contact=contact))


def _robot_at(x_m: float, y_m: float) -> RobotState:
    return RobotState(rid="r2", tick=1, pose=PoseData(x_m=x_m, y_m=y_m, theta_rad=0.0), cov_xy_m2=np.zeros((2, 2)),
                      error_cells2=0.0, behaviour="AVAILABLE")


def test_a_forward_move_moves_the_estimate_and_grows_its_covariance():
    estimate = Estimate(MOTION)
    estimate.pose = Pose(1.0, 1.0, 0.0)
    estimate.update(_forward(contact=False), others=[], cell_m=0.02)
    assert estimate.pose.x_m - 1.0 > 5 * abs(estimate.pose.y_m - 1.0) > 0.0  # ahead, with the calibrated drift
    assert np.linalg.det(estimate.cov) > 0.0 and estimate.bumps == type(estimate.bumps)([], maxlen=BUMPS_KEPT)


def test_a_bump_is_an_obstacle_unless_another_robot_stands_there_and_a_loop_close_forgets_them():
    estimate = Estimate(MOTION)
    estimate.pose = Pose(1.0, 1.0, 0.0)
    estimate.update(_forward(contact=True), others=[], cell_m=0.02)
    assert len(estimate.bumps) == 1 and estimate.bumps[0][0] > estimate.pose.x_m
    ahead = estimate.bumps[0]
    estimate.update(_forward(contact=True), others=[_robot_at(ahead[0] + 0.1, ahead[1])], cell_m=0.02)
    assert len(estimate.bumps) == 1  # that was the other robot: it moves on
    estimate.correct(Pose(2.0, 2.0, 0.0), np.eye(2) * 1e-4)
    assert estimate.pose == Pose(2.0, 2.0, 0.0) and len(estimate.bumps) == 0
