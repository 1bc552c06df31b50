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

from agora.robot_core.behaviours.base import (
    CONTINUE,
    Behaviour,
    Check,
    Outcome,
    RobotContext,
    StackEntry,
)
from agora.robot_core.behaviours.follow_path import FAILURES_KEY
from agora.robot_core.motion import MotionParams, Move
from agora.schemas.compute import NavigationData

CIRCLES = 2
"""How many circles to search before giving up."""
WAYPOINT_LEEWAY_M = 0.12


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
    name = "RECONNAISSANCE"
    level = "low"
    handles_contact = True  # a bump skips a search point; the search covers the area around the supervisor

    def check_state(self, ctx: RobotContext, entry: StackEntry) -> Check:
        target = entry.navigation.target_point
        supervisor = ctx.coalition.supervisor if ctx.coalition is not None else ""
        if target is None or not supervisor:
            return Check(Outcome.FAILURE, "nobody to look for")
        if any(s.rid == supervisor for s in ctx.sightings):
            return Check(Outcome.SUCCESS, f"found supervisor {supervisor}")
        if "points" not in entry.data:
            entry.data["points"] = search_points((float(target[0]), float(target[1])),
                                                 (ctx.pose.x_m, ctx.pose.y_m), ctx.motion)
            entry.data["point"], entry.data["turned"] = 0, 0
        elif ctx.contact:
            self._next_point(entry)
        points = entry.data["points"]
        while entry.data["point"] < len(points):
            if entry.data["turned"] >= rotations_per_turn(ctx.motion):
                self._next_point(entry)
                continue
            if entry.data["turned"] > 0:
                return CONTINUE  # turning on the spot
            point = points[entry.data["point"]]
            if math.hypot(point[0] - ctx.pose.x_m, point[1] - ctx.pose.y_m) <= WAYPOINT_LEEWAY_M:
                return CONTINUE
            failures = ctx.memory.get(FAILURES_KEY, 0)
            if entry.data.get("travelling"):
                # FOLLOW_PATH came back: turn here if it got close, or skip a point it could not reach.
                entry.data["travelling"] = False
                if failures > entry.data.get("failures_at_leg", failures):
                    self._next_point(entry)
                    continue
                return CONTINUE
            entry.data["travelling"] = True
            entry.data["failures_at_leg"] = failures
            return Check(Outcome.REQUIRE, "to the next search point", require="FOLLOW_PATH",
                         navigation=NavigationData(target_point=point, navigation_type="follow_path",
                                                   leeway_m=WAYPOINT_LEEWAY_M))
        return Check(Outcome.FAILURE, "searched every point")

    @staticmethod
    def _next_point(entry: StackEntry) -> None:
        entry.data["point"] += 1
        entry.data["turned"] = 0
        entry.data["travelling"] = False

    def next_move(self, ctx: RobotContext, entry: StackEntry) -> Move | None:
        if entry.data.get("point", 0) >= len(entry.data.get("points", [])):
            return None
        entry.data["turned"] = entry.data.get("turned", 0) + 1
        return Move.rotate(1)
