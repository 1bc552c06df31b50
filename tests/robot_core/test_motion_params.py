"""The robot file and the calibrated motion model (thesis section 4.2.4, Appendix B)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from agora.robot_core.geometry import Pose, move_jacobian
from agora.robot_core.motion import Move, MotionParams, default_robot_file, load_robot_file


@pytest.fixture(scope="module")
def params() -> MotionParams:
    return load_robot_file(default_robot_file())


def test_default_robot_file_is_platform_2_of_fig_b2(params: MotionParams) -> None:
    assert default_robot_file().is_file()
    assert params.base_move.delta_fwd_m == pytest.approx(0.058007307886548077)
    assert params.base_move.var_fwd_m2 == pytest.approx(6.258169911429055e-6)
    assert params.per_us.delta_fwd_m == pytest.approx(0.000337470627025e-3)
    assert params.rotation_left.delta_orient_rad == pytest.approx(0.828660059139694)
    assert params.rotation_right.delta_orient_rad == pytest.approx(-0.844227778449122)
    assert params.rotation_right.covar_fwd_lat_m2 == pytest.approx(0.397285147314804e-6)
    assert params.body_radius_m == pytest.approx(0.06)
    assert params.wheelbase_m == pytest.approx(0.106)
    assert (params.camera_width_px, params.camera_height_px) == (176, 143)
    assert params.camera_fov_rad == pytest.approx(math.radians(30), abs=1e-3)


def test_longest_forward_move_stays_within_the_camera_near_range(params: MotionParams) -> None:
    longest = params.forward_calibration(params.max_burst_us)
    assert longest.delta_fwd_m <= params.camera_near_m
    assert longest.delta_fwd_m > params.camera_near_m - 0.005  # and uses nearly all of it


def test_forward_calibration_is_linear_in_burst(params: MotionParams) -> None:
    b = 200_000
    cal = params.forward_calibration(b)
    assert cal.delta_fwd_m == pytest.approx(params.base_move.delta_fwd_m + b * params.per_us.delta_fwd_m)
    assert cal.var_lat_m2 == pytest.approx(params.base_move.var_lat_m2 + b * params.per_us.var_lat_m2)
    half = params.forward_calibration(b // 2)
    assert half.var_fwd_m2 == pytest.approx(0.5 * (cal.var_fwd_m2 + params.base_move.var_fwd_m2))
    with pytest.raises(ValueError, match="burst_us"):
        params.forward_calibration(params.max_burst_us + 1)


@pytest.mark.parametrize("distance_m", [0.07, 0.1, 0.15, 0.2123])
def test_burst_for_distance_is_the_smallest_burst_that_reaches(params: MotionParams, distance_m: float) -> None:
    burst = params.burst_for_distance(distance_m)
    assert params.forward_calibration(burst).delta_fwd_m >= distance_m
    assert params.forward_calibration(burst - 1).delta_fwd_m < distance_m


def test_burst_for_distance_clips_to_the_possible_range(params: MotionParams) -> None:
    assert params.burst_for_distance(0.01) == 0
    assert params.burst_for_distance(0.058) == 0
    assert params.burst_for_distance(5.0) == params.max_burst_us


def test_rotations_are_steps_of_about_0_836_rad(params: MotionParams) -> None:
    left = params.nominal_rotation(+1).delta_orient_rad
    right = params.nominal_rotation(-1).delta_orient_rad
    assert left > 0 > right
    assert 0.5 * (left - right) == pytest.approx(0.836443918794408, abs=1e-9)
    with pytest.raises(ValueError, match="direction"):
        params.nominal_rotation(0)


def test_expected_pose_follows_the_mean_in_the_robot_frame(params: MotionParams) -> None:
    start = Pose(x_m=1.0, y_m=2.0, theta_rad=math.pi / 2)
    cal = params.forward_calibration(100_000)
    end = params.expected_pose(start, Move.forward(100_000))
    # Facing +y: forward is +y, the robot's left is -x.
    assert end.y_m == pytest.approx(2.0 + cal.delta_fwd_m)
    assert end.x_m == pytest.approx(1.0 - cal.delta_lat_m)
    assert end.theta_rad == pytest.approx(math.pi / 2 + cal.delta_orient_rad)
    turned = params.expected_pose(start, Move.rotate(-1))
    assert turned.theta_rad == pytest.approx(math.pi / 2 + params.rotation_right.delta_orient_rad)


def test_d_theta_covariance_reproduces_the_calibrated_spread(params: MotionParams) -> None:
    cal = params.forward_calibration(300_000)
    c_move = params.move_covariance_d_theta(cal)
    assert np.allclose(c_move, c_move.T)
    assert np.all(np.linalg.eigvalsh(c_move) > 0)
    j = move_jacobian(distance_m=cal.delta_fwd_m, heading_rad=0.0)
    c_xy = j @ c_move @ j.T
    assert c_xy[0, 0] == pytest.approx(cal.var_fwd_m2)
    assert c_xy[1, 1] == pytest.approx(cal.var_lat_m2)
    assert c_xy[0, 1] == pytest.approx(cal.covar_fwd_lat_m2)
    # A rotation barely translates: the clamp keeps the direction variance finite.
    assert np.all(np.isfinite(params.move_covariance_d_theta(params.rotation_left)))


def test_move_constructors_and_validation() -> None:
    assert Move.rotate(1) == Move(kind="rotate", direction=1, burst_us=0)
    assert Move.forward(1000) == Move(kind="forward", direction=0, burst_us=1000)
    with pytest.raises(ValueError):
        Move.rotate(2)
    with pytest.raises(ValueError):
        Move.forward(-5)


def _without_line(text: str, startswith: str) -> str:
    return "\n".join(line for line in text.splitlines() if not line.startswith(startswith))


def test_missing_key_is_named(tmp_path: Path) -> None:
    text = default_robot_file().read_text()
    broken = tmp_path / "robot.toml"
    broken.write_text(_without_line(text, "max_burst_us"))
    with pytest.raises(ValueError, match=r"forward\.max_burst_us"):
        load_robot_file(broken)
    broken.write_text(text.replace("[battery]", "[batteries]"))
    with pytest.raises(ValueError, match=r"\[battery\]"):
        load_robot_file(broken)


def test_invalid_value_is_named(tmp_path: Path) -> None:
    text = default_robot_file().read_text()
    broken = tmp_path / "robot.toml"
    broken.write_text(text.replace("radius_m = 0.06", 'radius_m = "small"'))
    with pytest.raises(ValueError, match=r"body\.radius_m"):
        load_robot_file(broken)
    broken.write_text(text.replace("var_lat_mm2 = 0.658728670231838", "var_lat_mm2 = -3.0"))
    with pytest.raises(ValueError, match="positive definite"):
        load_robot_file(broken)
