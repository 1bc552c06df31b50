"""Robots seeing robots (thesis 5.2.1, figs. 5.1–5.3, table 5.1): colour models, faces, relative poses."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agora.robot_core.geometry import Pose, wrap_angle
from agora.robot_core.motion import default_robot_file, load_robot_file
from agora.robot_core.vision.camera import CameraModel
from agora.robot_core.vision.robot_detection import (
    RobotModels,
    detect_robot,
    detect_robots,
    observe_faces,
)
from agora.robot_core.vision.robot_faces import (
    LEFT,
    REAR,
    RIGHT,
    RobotBox,
    face_colour_index,
    marker_colours,
)
from agora.robot_core.vision.robot_training import (
    LabelledView,
    colour_statistics,
    train_robot_models,
)
from agora.sim.appearance import Scene
from agora.sim.camera import render_frame
from agora.sim.floors import generate_floor, generate_open_floor
from agora.sim.robot_views import robot_views

pytestmark = [pytest.mark.slow, pytest.mark.timeout(60)]
MOTION = load_robot_file(default_robot_file())
CAMERA = CameraModel.from_motion(MOTION)
BOX = RobotBox.from_motion(MOTION)
CHI2_3DOF_95 = 7.815


def _labelled(scene: Scene, n: int, seed: int, rid: str = "r2") -> list[LabelledView]:
    views = robot_views(scene, n, np.random.default_rng(seed), camera=CAMERA, rid=rid)
    return [LabelledView(v.frame.rgb, v.frame.colour_index, v.rid, v.relative) for v in views]


@pytest.fixture(scope="module")
def models() -> RobotModels:
    """Trained on one office floor, as the thesis trained on its own set of images."""
    scene = Scene.create(generate_floor(np.random.default_rng(21)), seed=21, robot_box=BOX)
    return train_robot_models(_labelled(scene, 80, seed=1), camera=CAMERA, box=BOX)


@pytest.fixture(scope="module")
def test_views() -> list[LabelledView]:
    """Fresh views on another floor, with other textures and light."""
    scene = Scene.create(generate_floor(np.random.default_rng(22)), seed=22, robot_box=BOX)
    return _labelled(scene, 100, seed=2)


def test_colour_models_tell_the_marker_colours_apart(models: RobotModels, test_views: list[LabelledView]) -> None:
    stats = {row.colour: row for row in colour_statistics(test_views, models.colours)}
    assert set(stats) == set(marker_colours("r2"))
    for row in stats.values():
        assert row.cells > 200
        assert row.proportion_incorrect < 0.1  # table 5.1: 0.001–0.15
        assert row.false_matches <= 0.01 * row.cells  # floor, walls, furniture and other faces
        # As in table 5.1: a cell is much nearer its own colour than any other.
        assert row.mean_best_other > 3 * row.mean_distance


def test_relative_poses_are_accurate_and_consistent_with_their_covariance(
        models: RobotModels, test_views: list[LabelledView]) -> None:
    rng = np.random.default_rng(5)
    errors, mahalanobis = [], []
    for view in test_views:
        # The broadcast heading is the observed robot's own noisy estimate.
        hint = view.relative.theta_rad + rng.normal(0.0, 0.1)
        seen = detect_robot(view.rgb, camera=CAMERA, models=models, rid=view.rid, observed_heading_hint_rad=hint)
        if seen is None:
            continue
        q = view.relative
        error = np.array([seen.pose_robot.x_m - q.x_m, seen.pose_robot.y_m - q.y_m,
                          wrap_angle(seen.pose_robot.theta_rad - q.theta_rad)])
        assert seen.cov.shape == (3, 3) and np.all(np.linalg.eigvalsh(seen.cov) > 0)
        errors.append(error)
        mahalanobis.append(float(error @ np.linalg.solve(seen.cov, error)))
    errors_arr, m2 = np.array(errors), np.array(mahalanobis)
    assert len(errors) >= 0.95 * len(test_views)  # the robot is found in (almost) every view
    distance_m = np.hypot(errors_arr[:, 0], errors_arr[:, 1])
    assert np.percentile(distance_m, 90) < 0.02 and distance_m.max() < 0.05  # "below a few cm"
    assert np.percentile(np.abs(errors_arr[:, 2]), 90) < 0.05
    # Errors as the covariances say: mean squared Mahalanobis distance near 3, most inside the 95 % ellipsoid.
    assert 1.5 < m2.mean() < 4.5
    assert (m2 < CHI2_3DOF_95).mean() >= 0.85


def test_faces_are_identified_and_the_hint_picks_the_side_facing_the_camera(models: RobotModels) -> None:
    scene = Scene.create(generate_open_floor(np.random.default_rng(0)), seed=3, robot_box=BOX)
    me = Pose(5.0, 5.0, 0.2)
    rng = np.random.default_rng(4)
    # Facing right (−90°) it shows its right side; facing left, its left side.
    for relative_heading, face in ((0.0, REAR), (-math.pi / 2, RIGHT), (math.pi / 2, LEFT)):
        other = me.moved(forward_m=0.34, dtheta_rad=relative_heading + 0.15)
        frame = render_frame(scene, me, camera=CAMERA, tick=0, rng=rng, robots={"r2": other})
        faces = observe_faces(frame.rgb, camera=CAMERA, models=models, rid="r2",
                              observed_heading_hint_rad=relative_heading)
        assert [f.face for f in faces] == [face]
        assert faces[0].colour == face_colour_index("r2", face)
        seen = detect_robot(frame.rgb, camera=CAMERA, models=models, rid="r2",
                            observed_heading_hint_rad=relative_heading)
        assert seen is not None
        assert seen.pose_robot.theta_rad == pytest.approx(relative_heading + 0.15, abs=0.03)
        assert seen.pose_robot.x_m == pytest.approx(0.34, abs=0.01)


def test_no_robot_or_another_robot_is_not_taken_for_r2(models: RobotModels) -> None:
    scene = Scene.create(generate_floor(np.random.default_rng(9)), seed=9, robot_box=BOX)
    me = Pose(2.0, 2.5, 0.4)
    rng = np.random.default_rng(6)
    empty = render_frame(scene, me, camera=CAMERA, tick=0, rng=rng)
    assert detect_robot(empty.rgb, camera=CAMERA, models=models, rid="r2", observed_heading_hint_rad=0.0) is None
    # r3 wears other colours (r3's are not even in these models, trained on r2): not r2.
    r3 = render_frame(scene, me, camera=CAMERA, tick=0, rng=rng, robots={"r3": me.moved(forward_m=0.33)})
    assert detect_robot(r3.rgb, camera=CAMERA, models=models, rid="r2", observed_heading_hint_rad=0.0) is None


def test_a_frame_of_the_wrong_size_is_refused(models: RobotModels) -> None:
    with pytest.raises(ValueError, match="uint8 image"):
        detect_robot(np.zeros((10, 10, 3), np.uint8), camera=CAMERA, models=models, rid="r2",
                     observed_heading_hint_rad=0.0)


def test_training_is_deterministic() -> None:
    scene = Scene.create(generate_floor(np.random.default_rng(23)), seed=23, robot_box=BOX)
    first, second = (train_robot_models(_labelled(scene, 40, seed=3), camera=CAMERA, box=BOX) for _ in range(2))
    assert first.edges == second.edges and first.cov_scale == second.cov_scale
    for colour in first.colours.colours:
        assert np.array_equal(first.colours.cells[colour].cov, second.colours.cells[colour].cov)


def test_two_robots_in_one_frame_are_each_found_where_they_stand() -> None:
    scene = Scene.create(generate_floor(np.random.default_rng(21)), seed=21, robot_box=BOX)
    # Models that know r2's and r3's colours.
    views = _labelled(scene, 25, seed=4, rid="r2") + _labelled(scene, 25, seed=5, rid="r3")
    both = train_robot_models(views, camera=CAMERA, box=BOX)
    open_scene = Scene.create(generate_open_floor(np.random.default_rng(0)), seed=4, robot_box=BOX)
    me = Pose(5.0, 5.0, -0.3)
    truth = {"r2": Pose(0.33, 0.06, 0.5), "r3": Pose(0.40, -0.07, -2.0)}
    placed = {rid: me.moved(forward_m=q.x_m, lateral_m=q.y_m, dtheta_rad=q.theta_rad) for rid, q in truth.items()}
    frame = render_frame(open_scene, me, camera=CAMERA, tick=0, rng=np.random.default_rng(8), robots=placed)
    found = detect_robots(frame.rgb, camera=CAMERA, models=both,
                          heading_hints_rad={"r2": 0.55, "r3": -2.05, "r4": 0.0})
    assert set(found) == {"r2", "r3"}  # r4 is not in the picture
    for rid, q in truth.items():
        p = found[rid].pose_robot
        assert math.hypot(p.x_m - q.x_m, p.y_m - q.y_m) < 0.01
        assert abs(wrap_angle(p.theta_rad - q.theta_rad)) < 0.05


def test_the_fusion_jacobian_is_the_derivative_of_the_residuals(models: RobotModels,
                                                                test_views: list[LabelledView]) -> None:
    from agora.robot_core.vision import robot_pose

    checked = 0
    for view in test_views[:20]:
        faces = observe_faces(view.rgb, camera=CAMERA, models=models, rid=view.rid,
                              observed_heading_hint_rad=view.relative.theta_rad)
        if not faces:
            continue
        q = np.array(view.relative.as_tuple()) + np.array([0.003, -0.002, 0.02])
        corner_of = {(fe.face, side): side for fe in faces for side in (1, -1)}
        use = {(fe.face, k): True for fe in faces for k in (0, 1)}
        use.update({(fe.face, 2 + side): True for fe in faces for side, _, _ in fe.corner_bearings_rad})
        _, jac = robot_pose._residuals_and_jacobian(q, faces, CAMERA, BOX, corner_of, use)
        for i in range(3):
            dq = np.zeros(3)
            dq[i] = 1e-7
            numeric = (robot_pose._residuals(q + dq, faces, CAMERA, BOX, corner_of, use)
                       - robot_pose._residuals(q - dq, faces, CAMERA, BOX, corner_of, use)) / 2e-7
            assert np.allclose(jac[:, i], numeric, rtol=1e-5, atol=1e-3)
        checked += 1
    assert checked >= 15
