"""An explorer finds its supervisor in its own camera frames (5.2.1, fig. 5.2) with the shipped robot model:
where the estimates say the supervisor can be in view the frame is searched and a detection becomes a
sighting with the detector's covariance; elsewhere the frame is not searched at all."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agora.agents.robot.vision import RobotFinder
from agora.deploy.robot_model import SHIPPED_ROBOT_MODEL, load_robot_model
from agora.robot_core.geometry import Pose
from agora.robot_core.motion import default_robot_file, load_robot_file
from agora.robot_core.vision.camera import CameraModel
from agora.robot_core.vision.robot_faces import RobotBox
from agora.robot_core.wire import pose_data
from agora.schemas.robot import RobotState
from agora.sim.appearance import Scene
from agora.sim.camera import render_frame
from agora.sim.floors import generate_open_floor

pytestmark = pytest.mark.timeout(30)
MOTION = load_robot_file(default_robot_file())
CAMERA = CameraModel.from_motion(MOTION)
SMALL_COV = np.eye(2) * 1e-4


def _state(rid: str, pose: Pose) -> RobotState:
    return RobotState(rid=rid, tick=1, pose=pose_data(pose), cov_xy_m2=SMALL_COV, error_cells2=1.0,
                      behaviour="SUPERVISION", is_at_destination=True)


@pytest.fixture(scope="module")
def finder() -> RobotFinder:
    return RobotFinder(load_robot_model(SHIPPED_ROBOT_MODEL), CAMERA, MOTION)


def test_the_supervisor_in_view_is_found_where_it_stands(finder: RobotFinder) -> None:
    scene = Scene.create(generate_open_floor(np.random.default_rng(1)), seed=31, robot_box=RobotBox.from_motion(MOTION))
    me = Pose(4.0, 4.0, 0.4)
    supervisor = me.moved(forward_m=0.36, lateral_m=0.03, dtheta_rad=1.0)
    frame = render_frame(scene, me, camera=CAMERA, tick=5, rng=np.random.default_rng(2), robots={"r1": supervisor})
    # The explorer's estimate is a little off, and the supervisor reports its pose with a little error.
    estimate = Pose(me.x_m + 0.02, me.y_m - 0.01, me.theta_rad + 0.03)
    reported = Pose(supervisor.x_m - 0.01, supervisor.y_m, supervisor.theta_rad + 0.05)
    (seen,) = finder.sightings(frame.rgb, pose=estimate, cov_xy_m2=SMALL_COV, looking_for=[_state("r1", reported)],
                               scan_id=42)
    assert list(finder.detections) == [(42, seen)]
    assert seen.rid == "r1"
    assert math.hypot(seen.x_m - 0.36, seen.y_m - 0.03) < 0.03        # the true relative position, not the estimate's
    assert abs(seen.theta_rad - 1.0) < 0.1
    assert seen.cov_xy_m2.shape == (2, 2) and np.all(np.linalg.eigvalsh(seen.cov_xy_m2) > 0)
    assert np.sqrt(np.trace(seen.cov_xy_m2)) < 0.05
    assert finder.searched == 1 and finder.found == {"r1": 1}


def test_frames_are_not_searched_when_the_supervisor_cannot_be_in_view(finder: RobotFinder) -> None:
    searched = finder.searched
    blank = np.zeros((CAMERA.height_px, CAMERA.width_px, 3), np.uint8)
    me = Pose(4.0, 4.0, 0.0)
    behind, far_off = me.moved(forward_m=-0.5), me.moved(forward_m=2.5)
    assert finder.sightings(blank, pose=me, cov_xy_m2=SMALL_COV,
                            looking_for=[_state("r1", behind), _state("r2", far_off)]) == []
    assert finder.searched == searched and finder.skipped >= 1
    # In view by the estimates, but not in the frame: searched, nothing found.
    assert finder.sightings(blank, pose=me, cov_xy_m2=SMALL_COV,
                            looking_for=[_state("r1", me.moved(forward_m=0.35))]) == []
    assert finder.searched == searched + 1
