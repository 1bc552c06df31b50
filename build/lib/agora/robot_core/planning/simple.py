"""A simple view planner for motion-constrained robots (4.2.4, first version).

The robot can only rotate in fixed steps (≈ 0.836 rad) and move forward in
bursts (≥ 58 mm, ≤ its near sensor range). To observe a target it must bring
the centre of its camera's view near the target. This planner turns by whole
rotation steps towards the target, then drives straight until the view centre
is as close to the target as the straight line allows, in bursts no longer than
the near range so that every burst ends on ground already seen. The thesis's
accurate Jacobian-inverse planner (figs. 4.9–4.13) is `planning/accurate.py`, the default.

Everything is planned with the calibration means (dead reckoning), so the plan
is what the robot believes will happen.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from agora.robot_core.geometry import Pose, wrap_angle
from agora.robot_core.motion import MotionParams, Move

ClearFn = Callable[[tuple[float, float], tuple[float, float]], bool]


@dataclass(frozen=True)
class ViewPlan:
    """Moves that bring the view centre near a target, and where they end."""

    moves: tuple[Move, ...]
    poses: tuple[Pose, ...]
    """The expected pose after each move."""
    view_error_m: float
    """Distance from the final view centre to the target."""

    @property
    def final_pose(self) -> Pose | None:
        return self.poses[-1] if self.poses else None


def view_distance_m(motion: MotionParams) -> float:
    """Distance from the robot centre to the centre of its camera footprint."""
    return 0.5 * (motion.camera_near_m + motion.camera_far_m)


def view_centre(pose: Pose, motion: MotionParams) -> tuple[float, float]:
    d = view_distance_m(motion)
    return (pose.x_m + d * math.cos(pose.theta_rad), pose.y_m + d * math.sin(pose.theta_rad))


def rotation_steps(pose: Pose, target_m: tuple[float, float], motion: MotionParams) -> int:
    """Signed number of rotation steps that best faces the target (+ left)."""
    bearing = math.atan2(target_m[1] - pose.y_m, target_m[0] - pose.x_m)
    turn = wrap_angle(bearing - pose.theta_rad)
    step = motion.rotation_left.delta_orient_rad if turn >= 0 else -motion.rotation_right.delta_orient_rad
    return int(round(turn / step)) * (1 if turn >= 0 else -1)


def max_forward_m(motion: MotionParams) -> float:
    return motion.forward_calibration(motion.max_burst_us).delta_fwd_m


def plan_view(pose: Pose, target_m: tuple[float, float], motion: MotionParams, *, leeway_m: float,
              is_clear: ClearFn, max_moves: int = 12) -> ViewPlan | None:
    """Plan rotations then forward bursts to view ``target_m``; None if it cannot be done.

    leeway_m: how far the final view centre may be from the target [m].
    is_clear(start_m, end_m): whether a straight move is safe on known terrain.
    """
    moves: list[Move] = []
    poses: list[Pose] = []
    current = pose
    steps = rotation_steps(pose, target_m, motion)
    for _ in range(abs(steps)):
        move = Move.rotate(1 if steps > 0 else -1)
        current = motion.expected_pose(current, move)
        moves.append(move)
        poses.append(current)
    ux, uy = math.cos(current.theta_rad), math.sin(current.theta_rad)
    along = (target_m[0] - current.x_m) * ux + (target_m[1] - current.y_m) * uy
    remaining = along - view_distance_m(motion)
    min_step = motion.base_move.delta_fwd_m
    max_step = max_forward_m(motion)
    while remaining > 0.5 * min_step:
        if len(moves) >= max_moves:
            return None
        burst = motion.burst_for_distance(min(remaining, max_step))
        move = Move.forward(burst)
        after = motion.expected_pose(current, move)
        if not is_clear((current.x_m, current.y_m), (after.x_m, after.y_m)):
            return None
        remaining -= after.x_m * ux + after.y_m * uy - (current.x_m * ux + current.y_m * uy)
        current = after
        moves.append(move)
        poses.append(current)
    cx, cy = view_centre(current, motion)
    error = math.hypot(target_m[0] - cx, target_m[1] - cy)
    if error > leeway_m:
        return None
    return ViewPlan(moves=tuple(moves), poses=tuple(poses), view_error_m=error)
