"""Robots seeing robots with the ideal sensor (5.2.1 as a noisy observation)."""

import numpy as np

from agora.robot_core.geometry import Pose
from agora.robot_core.loop_params import parse_relative_cov
from agora.robot_core.motion import default_robot_file, parse_robot_file
from agora.sim.floors import Floor
from agora.sim.sightings import sightings

ROBOT_TOML = default_robot_file().read_text()
MOTION = parse_robot_file(ROBOT_TOML)
COV = parse_relative_cov(ROBOT_TOML)
OPEN = Floor(name="open", occupied=np.zeros((100, 100), bool))
OBSERVER = Pose(1.0, 1.0, 0.0)


def seen(floor: Floor, others: dict[str, Pose], seed: int = 0) -> list:
    return sightings(floor, OBSERVER, others, motion=MOTION, relative_cov_m2=COV, rng=np.random.default_rng(seed))


def test_a_robot_in_the_camera_footprint_is_seen_near_where_it_stands():
    ahead = Pose(1.33, 1.0, 0.5)
    (sighting,) = seen(OPEN, {"r2": ahead})
    assert sighting.rid == "r2"
    assert abs(sighting.x_m - 0.33) < 0.1 and abs(sighting.y_m) < 0.1
    assert abs(sighting.theta_rad - 0.5) < 1e-9  # relative heading, from the broadcast orientation


def test_robots_behind_beside_or_beyond_range_are_not_seen():
    others = {"behind": Pose(0.7, 1.0, 0.0), "beside": Pose(1.0, 1.4, 0.0), "far": Pose(2.5, 1.0, 0.0)}
    assert seen(OPEN, others) == []


def test_a_wall_between_hides_the_robot():
    occupied = np.zeros((100, 100), bool)
    occupied[:, 57] = True  # a wall at x = 1.14 m, between the observer and the robot at 1.33 m
    assert seen(Floor(name="wall", occupied=occupied), {"r2": Pose(1.33, 1.0, 0.0)}) == []


def test_the_noise_comes_from_the_injected_generator():
    others = {"r2": Pose(1.33, 1.02, 0.0)}
    assert seen(OPEN, others, seed=3) == seen(OPEN, others, seed=3)
    assert seen(OPEN, others, seed=3) != seen(OPEN, others, seed=4)
