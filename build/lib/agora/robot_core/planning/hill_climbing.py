"""Hill-climbing view planning: the alternative the thesis compares against (4.2.4, fig. 4.13).

At each step the robot takes whichever single move (a rotation step either
way, or the full forward burst the long-range behaviours drive) brings the centre of its view
closest to the target, and stops when the view centre is within the leeway.
The thesis took this approach from its long-range behaviours (FOLLOW_PATH,
WIDE_AREA_EXPLORATION); with coarse rotation steps and a shortest forward move
of 58 mm it often has to back away and come round again, so its estimate of
the number of moves is low (1.46 on average in the thesis) and the moves it
really needs are many more (5.13). Its ``moves`` are that greedy estimate,
planned with the calibration means like the other planners.
"""

from __future__ import annotations

import math

from agora.robot_core.geometry import Pose
from agora.robot_core.motion import MotionParams, Move
from agora.robot_core.planning.simple import ClearFn, ViewPlan, view_centre

FORWARD_FRACTIONS = (1.0,)
"""Forward bursts tried at each step, as fractions of the longest burst: the long-range
behaviours it comes from drive full bursts."""
MIN_GAIN_M = 1e-6
"""A move must bring the view centre at least this much closer [m]."""


def _view_error(pose: Pose, target_m: tuple[float, float], motion: MotionParams) -> float:
    cx, cy = view_centre(pose, motion)
    return math.hypot(target_m[0] - cx, target_m[1] - cy)


def plan_view_hill_climbing(pose: Pose, target_m: tuple[float, float], motion: MotionParams, *,
                            leeway_m: float, is_clear: ClearFn, max_moves: int = 20) -> ViewPlan | None:
    """Greedy moves that bring the view centre within ``leeway_m`` of ``target_m``.

    pose: the robot's (estimated) pose.
    target_m: the point to view, world frame [m].
    leeway_m: how far the final view centre may be from the target [m].
    is_clear(start_m, end_m): whether a straight forward move is safe on known terrain.
    max_moves: give up after this many moves.

    Returns None when no move brings the view centre closer or ``max_moves`` is reached.
    """
    if leeway_m <= 0.0:
        raise ValueError(f"leeway_m must be > 0, got {leeway_m}")
    candidates = (Move.rotate(1), Move.rotate(-1),
                  *(Move.forward(round(f * motion.max_burst_us)) for f in FORWARD_FRACTIONS))
    moves: list[Move] = []
    poses: list[Pose] = []
    current = pose
    error = _view_error(current, target_m, motion)
    while error > leeway_m:
        if len(moves) >= max_moves:
            return None
        best: tuple[float, Move, Pose] | None = None
        for move in candidates:
            after = motion.expected_pose(current, move)
            after_error = _view_error(after, target_m, motion)
            if after_error > error - MIN_GAIN_M or (best is not None and after_error >= best[0]):
                continue
            if move.kind == "forward" and not is_clear((current.x_m, current.y_m), (after.x_m, after.y_m)):
                continue
            best = (after_error, move, after)
        if best is None:
            return None
        error, move, current = best
        moves.append(move)
        poses.append(current)
    return ViewPlan(moves=tuple(moves), poses=tuple(poses), view_error_m=error)


def escape_move(pose: Pose, motion: MotionParams, *, is_clear: ClearFn) -> Move:
    """The move a stuck hill climber makes: away, to observe the target again (4.2.4).

    When no single move brings the view centre closer, a greedy robot
    "frequently [has] to navigate away from the target in order to try to
    observe it again": it drives a full burst on if that is clear, and
    otherwise turns a step, and then climbs again from wherever it got to.
    """
    forward = Move.forward(motion.max_burst_us)
    after = motion.expected_pose(pose, forward)
    if is_clear((pose.x_m, pose.y_m), (after.x_m, after.y_m)):
        return forward
    return Move.rotate(1)
