"""RECONNAISSANCE (5.2.3): search for a supervisor that is not where it should be.

CLOSE_LOOP pushes it, with the supervisor's position as the navigation's
target point, when the explorer stands where it should see the supervisor and
does not: its own error put it elsewhere. The robot follows circles around that
position and turns fully at each point on them. The first circle's radius is
about the camera's range and the points on a circle are about twice that apart,
so the search covers the ground around the supervisor; later circles grow by
the same step. It succeeds as soon as the camera shows the supervisor, and
fails when every point has been visited. A bump does not end the search: the
robot gives up the point it was at or making for and goes on to the next.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from agora.robot_core.behaviours.base import (
    CONTINUE,
    Behaviour,
    BehaviourState,
    Check,
    Outcome,
    RobotContext,
    StackEntry,
)
from agora.robot_core.behaviours.names import BehaviourName
from agora.robot_core.behaviours.follow_path import FAILURES_KEY
from agora.robot_core.motion import MotionParams, Move
from agora.schemas.compute import NavigationData

CIRCLES = 2
"""How many circles to search before giving up."""
WAYPOINT_LEEWAY_M = 0.12


@dataclass
class ReconnaissanceState(BehaviourState):
    """One search."""

    points: list[tuple[float, float]] | None = None
    """The search points [m] (None: not laid out yet)."""
    point: int = 0
    """The search point being made for or turned at."""
    turned: int = 0
    """Rotation steps turned at that point."""
    travelling: bool = False
    """FOLLOW_PATH was pushed towards that point and has not come back yet."""
    failures_at_leg: int | None = None
    """FOLLOW_PATH's failure count when it was pushed (``follow_path.FAILURES_KEY``)."""


def search_points(centre_m: tuple[float, float], start_m: tuple[float, float], motion: MotionParams, *,
                  circles: int = CIRCLES) -> list[tuple[float, float]]:
    """Points on circles around ``centre_m``, starting on each circle nearest ``start_m``.

    Radius of circle k: k times the camera's far range; points about twice the
    far range apart (at least three per circle).
    """
    reach = motion.camera_far_m
    start_angle = math.atan2(start_m[1] - centre_m[1], start_m[0] - centre_m[0])
    points = []
    for k in range(1, circles + 1):
        radius = k * reach
        count = max(3, int(math.ceil(2 * math.pi * radius / (2 * reach))))
        for n in range(count):
            angle = start_angle + 2 * math.pi * n / count
            points.append((centre_m[0] + radius * math.cos(angle), centre_m[1] + radius * math.sin(angle)))
    return points


def rotations_per_turn(motion: MotionParams) -> int:
    """Rotation steps in one full turn."""
    return int(math.ceil(2 * math.pi / abs(motion.rotation_left.delta_orient_rad)))


class Reconnaissance(Behaviour):
    name = BehaviourName.RECONNAISSANCE
    level = "low"
    handles_contact = True  # a bump skips a search point; the search covers the area around the supervisor
    State = ReconnaissanceState

    def check_state(self, ctx: RobotContext, entry: StackEntry) -> Check:
        target = entry.navigation.target_point
        supervisor = ctx.coalition.supervisor if ctx.coalition is not None else ""
        if target is None or not supervisor:
            return Check(Outcome.FAILURE, "nobody to look for")
        if any(s.rid == supervisor for s in ctx.sightings):
            return Check(Outcome.SUCCESS, f"found supervisor {supervisor}")
        state = entry.state_as(ReconnaissanceState)
        if state.points is None:
            state.points = search_points((float(target[0]), float(target[1])), (ctx.pose.x_m, ctx.pose.y_m),
                                         ctx.motion)
            state.point, state.turned = 0, 0
        elif ctx.contact:
            self._next_point(state)
        points = state.points
        while state.point < len(points):
            if state.turned >= rotations_per_turn(ctx.motion):
                self._next_point(state)
                continue
            if state.turned > 0:
                return CONTINUE  # turning on the spot
            point = points[state.point]
            if math.hypot(point[0] - ctx.pose.x_m, point[1] - ctx.pose.y_m) <= WAYPOINT_LEEWAY_M:
                return CONTINUE
            failures = FAILURES_KEY.get(ctx.memory, 0)
            if state.travelling:
                # FOLLOW_PATH came back: turn here if it got close, or skip a point it could not reach.
                state.travelling = False
                if failures > (failures if state.failures_at_leg is None else state.failures_at_leg):
                    self._next_point(state)
                    continue
                return CONTINUE
            state.travelling = True
            state.failures_at_leg = failures
            return Check(Outcome.REQUIRE, "to the next search point", require=BehaviourName.FOLLOW_PATH,
                         navigation=NavigationData(target_point=point, navigation_type="follow_path",
                                                   leeway_m=WAYPOINT_LEEWAY_M))
        return Check(Outcome.FAILURE, "searched every point")

    @staticmethod
    def _next_point(state: ReconnaissanceState) -> None:
        state.point += 1
        state.turned = 0
        state.travelling = False

    def next_move(self, ctx: RobotContext, entry: StackEntry) -> Move | None:
        state = entry.state_as(ReconnaissanceState)
        if state.point >= len(state.points or []):
            return None
        state.turned += 1
        return Move.rotate(1)
