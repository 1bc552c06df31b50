"""Dead reckoning with a compass (2.2.3)."""

from itertools import pairwise

import numpy as np
import pytest

from agora.robot_core.estimation import dead_reckon
from agora.robot_core.geometry import Pose, error_magnitude_cells2
from agora.robot_core.motion import Move, default_robot_file, load_robot_file

MOTION = load_robot_file(default_robot_file())


def test_forward_moves_integrate_the_mean_and_grow_the_error():
    pose, cov = Pose(1.0, 1.0, 0.0), np.zeros((2, 2))
    errors = []
    for _ in range(10):
        pose, cov = dead_reckon(pose, cov, Move.forward(MOTION.max_burst_us), 0.0, MOTION)
        errors.append(error_magnitude_cells2(cov))
    expected_x = 1.0 + 10 * MOTION.forward_calibration(MOTION.max_burst_us).delta_fwd_m
    assert pose.x_m == pytest.approx(expected_x)
    assert all(b > a for a, b in pairwise(errors))
    assert np.allclose(cov, cov.T)


def test_heading_comes_from_the_compass_and_no_move_keeps_the_covariance():
    cov = np.diag([1e-4, 2e-4])
    pose, after = dead_reckon(Pose(0.0, 0.0, 0.3), cov, None, 1.2, MOTION)
    assert pose.theta_rad == 1.2 and (pose.x_m, pose.y_m) == (0.0, 0.0)
    assert np.array_equal(after, cov)
    rotated, _ = dead_reckon(Pose(0.0, 0.0, 0.0), cov, Move.rotate(1), 0.81, MOTION)
    assert rotated.theta_rad == 0.81


def test_a_bumped_forward_move_is_believed_half_done_and_less_certain():
    start = Pose(0.0, 0.0, 0.0)
    move = Move.forward(MOTION.max_burst_us)
    free, free_cov = dead_reckon(start, np.zeros((2, 2)), move, 0.0, MOTION)
    bumped, bumped_cov = dead_reckon(start, np.zeros((2, 2)), move, 0.0, MOTION, contact=True)
    assert bumped.x_m == pytest.approx(free.x_m / 2, rel=1e-9)
    assert bumped_cov[0, 0] > free_cov[0, 0]  # the stop could be anywhere along the move
    assert bumped_cov[1, 1] == pytest.approx(free_cov[1, 1])
