"""AVOID_COLLISION (2.2.2, fig. 4.8): turn away from a robot that is close ahead.

A low-level behaviour: pushed above whatever the robot is doing when another
robot's estimated position is within ``DANGER_M`` and in front of it; the robot
rotates away until nobody is ahead, then pops back to the behaviour below.
Only a robot that moves is a collision risk. One that stands still (stopped
for good, or a supervisor at its post, for its explorer the landmark) is an
obstacle on the navigation map that the planners keep off, and turning away
from it each time the path leads past would only undo them: a robot stopped
beside a doorway had the next one turning to and fro in front of it for its
whole battery.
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
from agora.robot_core.geometry import wrap_angle
from agora.robot_core.motion import Move

DANGER_M = 0.35
"""Another robot nearer than this, ahead, is a collision risk."""
AHEAD_RAD = math.radians(60.0)
"""Half-angle of 'ahead'."""
MAX_TURNS = 8


@dataclass
class AvoidCollisionState(BehaviourState):
    turns: int = 0
    """Rotation steps turned away so far."""


def nearest_ahead(ctx: RobotContext) -> tuple[float, float] | None:
    """(distance, bearing) of the nearest robot within DANGER_M ahead, or None."""
    best = None
    for rid, x, y in ctx.others_m:
        if rid in ctx.standing:
            continue
        distance = math.hypot(x - ctx.pose.x_m, y - ctx.pose.y_m)
        bearing = wrap_angle(math.atan2(y - ctx.pose.y_m, x - ctx.pose.x_m) - ctx.pose.theta_rad)
        if distance < DANGER_M and abs(bearing) < AHEAD_RAD and (best is None or distance < best[0]):
            best = (distance, bearing)
    return best


class AvoidCollision(Behaviour):
    name = BehaviourName.AVOID_COLLISION
    level = "low"
    State = AvoidCollisionState

    def triggered(self, ctx: RobotContext) -> bool:
        return nearest_ahead(ctx) is not None

    def check_state(self, ctx: RobotContext, entry: StackEntry) -> Check:
        if nearest_ahead(ctx) is None:
            return Check(Outcome.SUCCESS, "nobody ahead")
        if entry.state_as(AvoidCollisionState).turns >= MAX_TURNS:
            return Check(Outcome.FAILURE, "still blocked after turning")
        return CONTINUE

    def next_move(self, ctx: RobotContext, entry: StackEntry) -> Move | None:
        threat = nearest_ahead(ctx)
        if threat is None:
            return None
        entry.state_as(AvoidCollisionState).turns += 1
        return Move.rotate(-1 if threat[1] >= 0 else 1)
