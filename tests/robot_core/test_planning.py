"""The simple view planner and the known-terrain clearance check (4.2.4, 2.2.4)."""

import math

import numpy as np

from agora.robot_core.cells import UNMAPPED, encode_cells
from agora.robot_core.geometry import Pose
from agora.robot_core.local_map import LocalMap, MapGeometry
from agora.robot_core.motion import default_robot_file, load_robot_file
from agora.robot_core.planning.clearance import move_is_clear
from agora.robot_core.planning.simple import plan_view, view_centre

MOTION = load_robot_file(default_robot_file())
GEOMETRY = MapGeometry(env_cells=168)
FREE = int(encode_cells(False, 0.0, error_scale=40.0))
OCC = int(encode_cells(True, 0.0, error_scale=40.0))


def _local_map(fill: int) -> LocalMap:
    return LocalMap.from_base(GEOMETRY, (1, 1), np.full((84, 84), fill, dtype=np.uint8))


def test_a_target_ahead_is_reached_by_forward_bursts_within_the_leeway():
    pose = Pose(1.68, 1.68, 0.0)
    target = (1.68 + 0.33 + 0.35, 1.68)
    plan = plan_view(pose, target, MOTION, leeway_m=0.1, is_clear=lambda a, b: True)
    assert plan is not None and plan.moves
    assert all(m.kind == "forward" for m in plan.moves)
    cx, cy = view_centre(plan.final_pose, MOTION)
    assert math.hypot(cx - target[0], cy - target[1]) == plan.view_error_m <= 0.1


def test_a_target_behind_needs_rotation_steps_first():
    pose = Pose(1.68, 1.68, 0.0)
    plan = plan_view(pose, (1.68 - 0.6, 1.68), MOTION, leeway_m=0.15, is_clear=lambda a, b: True)
    assert plan is not None
    rotations = [m for m in plan.moves if m.kind == "rotate"]
    assert 3 <= len(rotations) <= 4 and plan.moves[: len(rotations)] == tuple(rotations)


def test_no_plan_when_the_way_is_not_clear():
    pose = Pose(1.68, 1.68, 0.0)
    assert plan_view(pose, (2.4, 1.68), MOTION, leeway_m=0.1, is_clear=lambda a, b: False) is None


def test_moves_only_over_known_free_terrain():
    free = _local_map(FREE)
    start, end = (1.2, 1.2), (1.4, 1.2)
    assert move_is_clear(free, start, end, radius_m=0.06)
    wall = _local_map(FREE)
    wall.grid[:, 36] = OCC  # a wall across the path at x = (28 + 36) cells
    wall_x = (28 + 36.5) * 0.02
    assert start[0] < wall_x < end[0]
    assert not move_is_clear(wall, start, end, radius_m=0.06)
    unknown = _local_map(UNMAPPED)
    assert not move_is_clear(unknown, start, end, radius_m=0.06)  # destination never seen
    outside = _local_map(FREE)
    assert not move_is_clear(outside, start, (3.0, 1.2), radius_m=0.06)  # leaves the local map
