"""The camera model (thesis 4.2.3): pixel ↔ floor round trips and the footprint it sees."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from agora.robot_core.motion import default_robot_file, load_robot_file, parse_robot_file
from agora.robot_core.vision.camera import CameraModel, solve_mounting
from agora.robot_core.vision.robot_faces import RobotBox


def _pixel_grid(camera: CameraModel) -> tuple[np.ndarray, np.ndarray]:
    v, u = np.mgrid[0 : camera.height_px, 0 : camera.width_px]
    return u.astype(np.float64), v.astype(np.float64)


def test_bottom_and_top_rows_meet_the_floor_at_the_robot_files_near_and_far_range() -> None:
    params = load_robot_file(default_robot_file())
    camera = CameraModel.from_motion(params)
    c_u, _ = camera.principal_px
    ground = camera.ground_of_pixels(np.array([c_u, c_u]), np.array([camera.height_px - 1, 0]))
    assert ground[0] == pytest.approx([params.camera_near_m, 0.0], abs=1e-9)
    assert ground[1] == pytest.approx([params.camera_far_m, 0.0], abs=1e-9)
    # The whole image lies on the floor between those rows, wider far than near (a trapezoid).
    u, v = _pixel_grid(camera)
    every = camera.ground_of_pixels(u, v)
    assert np.isfinite(every).all()
    assert every[..., 0].min() == pytest.approx(0.22, abs=1e-9) and every[..., 0].max() == pytest.approx(0.44, abs=1e-9)
    far_half_width, near_half_width = np.abs(every[0, :, 1]).max(), np.abs(every[-1, :, 1]).max()
    assert far_half_width > 2 * near_half_width
    # About 30 degrees across: the far corners subtend the field of view from the camera.
    assert 2 * math.atan2(far_half_width, 0.44 - camera.forward_offset_m) == pytest.approx(camera.hfov_rad, rel=0.01)


def test_default_camera_is_the_solved_mounting_of_the_default_robot_file() -> None:
    solved = CameraModel.from_motion(load_robot_file(default_robot_file()))
    assert dataclasses.astuple(CameraModel()) == pytest.approx(dataclasses.astuple(solved))
    # Mounted a little below 0.1 m, about 0.11 m ahead of the centre (fig. 4.3 marks 109 mm).
    assert 0.08 < solved.height_m < 0.11 and 0.10 < solved.forward_offset_m < 0.12


def test_pixel_to_floor_to_pixel_round_trip_over_every_pixel() -> None:
    camera = CameraModel()
    u, v = _pixel_grid(camera)
    back = camera.pixels_of_ground(camera.ground_of_pixels(u, v))
    assert np.abs(back[..., 0] - u).max() < 1e-9 and np.abs(back[..., 1] - v).max() < 1e-9


def test_floor_to_pixel_to_floor_round_trip_and_points_above_the_floor() -> None:
    camera = CameraModel()
    rng = np.random.default_rng(3)
    floor = np.column_stack([rng.uniform(0.22, 0.44, 500), rng.uniform(-0.08, 0.08, 500)])
    uv = camera.pixels_of_ground(floor)
    seen = camera.in_image(uv)
    assert seen.mean() > 0.6
    assert np.abs(camera.ground_of_pixels(uv[:, 0], uv[:, 1]) - floor).max() < 1e-9
    # A point raised above the floor appears higher in the image (smaller v) on the same ray.
    raised = camera.pixels_of_points(np.array([[0.30, 0.0, 0.03]]))[0]
    flat = camera.pixels_of_ground(np.array([[0.30, 0.0]]))[0]
    assert raised[1] < flat[1] and raised[0] == pytest.approx(flat[0])


def test_rays_that_miss_the_floor_and_points_behind_the_camera_give_nan() -> None:
    level = CameraModel(tilt_rad=0.0)
    ground = level.ground_of_pixels(np.array([87.5, 87.5]), np.array([0.0, 142.0]))
    assert np.isnan(ground[0]).all()  # above the horizon
    assert np.isfinite(ground[1]).all()  # below it
    behind = CameraModel().pixels_of_points(np.array([[-0.5, 0.0, 0.0]]))
    assert np.isnan(behind).all()


def test_impossible_footprints_and_cameras_are_refused() -> None:
    with pytest.raises(ValueError, match="near_m < far_m"):
        CameraModel.from_footprint(near_m=0.44, far_m=0.22)
    with pytest.raises(ValueError, match="floor only"):
        solve_mounting(width_px=176, height_px=143, hfov_rad=0.5236, tilt_rad=0.1, near_m=0.2, far_m=0.4)
    with pytest.raises(ValueError, match="height_m"):
        CameraModel(height_m=0.0)


def test_the_robot_file_gives_the_marked_box_and_refuses_a_bad_one() -> None:
    text = default_robot_file().read_text()
    params = parse_robot_file(text)
    assert RobotBox.from_motion(params) == RobotBox(length_m=0.12, width_m=0.10, height_m=0.06)
    # Robot files from before the camera have no box keys: the default box.
    older = "\n".join(line for line in text.splitlines() if not line.startswith("box_"))
    assert RobotBox.from_motion(parse_robot_file(older)) == RobotBox()
    with pytest.raises(ValueError, match="body.box_height_m must be > 0"):
        parse_robot_file(text.replace("box_height_m = 0.06", "box_height_m = -0.06"))
