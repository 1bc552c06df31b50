"""Which sensor hands out sightings (5.2.1): the ideal one reports the robots in view as noisy observations;
with the camera the world reports none (the robots find each other in their frames) and only counts, for
scoring, the robots that truly were in view."""

from __future__ import annotations

import numpy as np
import pytest

from agora.robot_core.loop_params import parse_relative_cov
from agora.robot_core.motion import default_robot_file, load_robot_file
from agora.sim.floors import generate_open_floor
from agora.sim.world import WorldState

MOTION = load_robot_file(default_robot_file())
COV = parse_relative_cov(default_robot_file().read_text(encoding="utf-8"))


def _world(sensor: str) -> WorldState:
    world = WorldState.create(generate_open_floor(np.random.default_rng(0)), MOTION, ["r1", "r2"], seed=4,
                              sensor=sensor, relative_cov_m2=COV)
    r1 = world.robots["r1"].pose
    world.robots["r2"].pose = r1.moved(forward_m=0.35, dtheta_rad=0.5)   # right in front of r1's camera
    return world


def test_the_ideal_sensor_reports_the_robot_in_view():
    world = _world("ideal")
    (seen,) = world.capture("r1", 1).sightings
    assert seen.rid == "r2" and abs(seen.x_m - 0.35) < 0.1 and seen.cov_xy_m2 is None
    assert world.capture("r2", 1).sightings == []                      # r1 is behind r2
    assert world.sightings_given == 1 and world.in_view == {}


def test_with_the_camera_the_world_reports_no_sightings_but_draws_the_robot():
    world = _world("camera")
    reply = world.capture("r1", 1)
    assert reply.sightings == [] and reply.frame is not None
    assert world.sightings_given == 0 and world.in_view == {("r1", "r2"): 1}
    ((scan_id, rid), truth), = world.true_relative.items()             # the truth to score detections with
    assert scan_id == reply.frame.scan_id and rid == "r2"
    assert truth.x_m == pytest.approx(0.35) and truth.theta_rad == pytest.approx(0.5)
    # The frame shows r2: the same capture without it differs where r2 stands.
    alone = _world("camera")
    alone.robots["r2"].pose = alone.robots["r1"].pose.moved(forward_m=-2.0)
    assert not np.array_equal(alone.capture("r1", 1).frame.rgb, reply.frame.rgb)
