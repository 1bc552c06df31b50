"""Poses, covariance propagation (eq. 2.5) and error magnitude (2.2.3, 3.2.2)."""

import math
from itertools import pairwise

import numpy as np
import pytest

from agora.robot_core.geometry import (
    CELL_M,
    Pose,
    error_ellipse,
    error_magnitude_cells2,
    move_jacobian,
    propagate_covariance,
    wrap_angle,
)


@pytest.mark.parametrize(
    ("theta", "expected"),
    [(0.0, 0.0), (math.pi, math.pi), (-math.pi, math.pi), (3 * math.pi, math.pi),
     (1.5 * math.pi, -0.5 * math.pi), (-2.5 * math.pi, -0.5 * math.pi), (7.0, 7.0 - 2 * math.pi)],
)
def test_wrap_angle_lands_in_half_open_interval(theta, expected):
    wrapped = wrap_angle(theta)
    assert -math.pi < wrapped <= math.pi
    assert wrapped == pytest.approx(expected)


def test_moved_translates_in_robot_frame_before_turning():
    pose = Pose(1.0, 2.0, math.pi / 2)  # facing +y
    ahead = pose.moved(forward_m=0.5)
    assert ahead.as_tuple() == pytest.approx((1.0, 2.5, math.pi / 2))
    left = pose.moved(forward_m=0.0, lateral_m=0.5)  # left of +y is -x
    assert left.as_tuple() == pytest.approx((0.5, 2.0, math.pi / 2))
    turned = pose.moved(forward_m=0.5, dtheta_rad=math.pi)
    assert turned.as_tuple() == pytest.approx((1.0, 2.5, -math.pi / 2))  # wrapped


def test_move_jacobian_matches_eq_2_4():
    jac = move_jacobian(distance_m=2.0, heading_rad=math.pi / 6)
    c, s = math.cos(math.pi / 6), math.sin(math.pi / 6)
    np.testing.assert_allclose(jac, [[c, -2 * s], [s, 2 * c]])


def test_propagate_covariance_hand_computed():
    # heading 0: J = [[1, 0], [0, d]] so J M Jᵀ = [[a, d b], [d b, d² c]]
    cov0 = np.diag([1e-4, 2e-4])
    move = np.array([[4e-6, 1e-6], [1e-6, 9e-4]])
    out = propagate_covariance(cov0, distance_m=0.1, heading_rad=0.0, move_cov=move)
    np.testing.assert_allclose(out, [[1e-4 + 4e-6, 1e-7], [1e-7, 2e-4 + 9e-6]], rtol=1e-12)
    # heading pi/2: J = [[0, -d], [1, 0]], so the heading variance spreads along x
    out = propagate_covariance(cov0, distance_m=0.1, heading_rad=math.pi / 2, move_cov=np.diag([4e-6, 9e-4]))
    np.testing.assert_allclose(out, [[1e-4 + 9e-6, 0.0], [0.0, 2e-4 + 4e-6]], atol=1e-18)
    np.testing.assert_array_equal(cov0, np.diag([1e-4, 2e-4]))  # input untouched
    assert out is not cov0


def test_error_grows_over_a_sequence_of_moves():
    rng = np.random.default_rng(3)
    move = np.array([[1e-5, 2e-6], [2e-6, 4e-4]])
    cov = np.zeros((2, 2))
    magnitudes = []
    for _ in range(20):
        cov = propagate_covariance(
            cov, distance_m=float(rng.uniform(0.06, 0.2)), heading_rad=float(rng.uniform(-math.pi, math.pi)),
            move_cov=move,
        )
        np.testing.assert_array_equal(cov, cov.T)
        assert np.all(np.linalg.eigvalsh(cov) >= 0)
        magnitudes.append(error_magnitude_cells2(cov))
    assert all(b > a for a, b in pairwise(magnitudes))
    assert magnitudes[-1] > 10 * magnitudes[0]


def test_error_magnitude_of_diagonal_covariance():
    sx, sy = 0.03, 0.05
    cov = np.diag([sx**2, sy**2])
    assert error_magnitude_cells2(cov) == pytest.approx(sx * sy / CELL_M**2)  # 3.75 cells²
    assert error_magnitude_cells2(cov, cell_m=0.01) == pytest.approx(sx * sy / 0.01**2)


def test_error_magnitude_is_rotation_invariant_and_clips_rounding():
    rot = np.array([[math.cos(0.7), -math.sin(0.7)], [math.sin(0.7), math.cos(0.7)]])
    cov = np.diag([4e-4, 1e-4])
    assert error_magnitude_cells2(rot @ cov @ rot.T) == pytest.approx(error_magnitude_cells2(cov))
    singular = np.array([[1e-4, 1e-4], [1e-4, 1e-4 - 1e-20]])  # det slightly negative
    assert error_magnitude_cells2(singular) == pytest.approx(0.0, abs=1e-6)


def test_error_ellipse_axes_and_angle():
    major, minor, angle = error_ellipse(np.diag([4e-4, 1e-4]))
    assert (major, minor, angle) == pytest.approx((0.02, 0.01, 0.0))
    rot = np.array([[math.cos(0.5), -math.sin(0.5)], [math.sin(0.5), math.cos(0.5)]])
    major, minor, angle = error_ellipse(rot @ np.diag([4e-4, 1e-4]) @ rot.T)
    assert (major, minor, angle) == pytest.approx((0.02, 0.01, 0.5))
    assert math.pi * major * minor / math.pi / CELL_M**2 == pytest.approx(
        error_magnitude_cells2(rot @ np.diag([4e-4, 1e-4]) @ rot.T)
    )
