"""WANDER: an example behaviour plug-in for agora.

A high-level, profit-centric behaviour: the robot drives straight ahead in
full forward bursts and turns on the spot when it bumps into something or its
local map shows an obstacle just ahead. It is worth a little while the local
map still has unmapped ground, so a robot with nothing better to do wanders
into the unknown. Each adoption lasts ``LEG_ITERATIONS`` iterations; then the
robot is AVAILABLE again and re-evaluates every behaviour it has.

It shows the three things a behaviour must get right:

- ``calculate_profit`` is pure: it reads only the ``ProfitRequest`` and returns
  a ``ProfitReply``, so a compute worker can answer it for the robot;
- ``check_state`` and ``next_move`` read only the ``RobotContext`` and keep
  their per-adoption state in a dataclass of their own (``WanderState``, named
  as the behaviour's ``State``; ``entry.state_as(WanderState)`` reads it);
- no randomness and no I/O: the same mission gives the same moves.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agora.robot_core.behaviours.base import (
    CONTINUE,
    Behaviour,
    BehaviourState,
    Check,
    Outcome,
    RobotContext,
    StackEntry,
)
from agora.robot_core.cells import UNMAPPED, is_occupied
from agora.robot_core.motion import Move
from agora.schemas.compute import ProfitReply, ProfitRequest

NAME = "WANDER"
WORTH = 0.01
"""Utility of a local map that is all unmapped; a fraction of that for one partly mapped. Small, so that any
exploration target worth its cost wins over wandering."""
LEG_ITERATIONS = 20
"""Iterations of one adoption; then the robot chooses again."""
LOOK_AHEAD_M = 0.10
"""An obstacle on the local map this far beyond the body's edge, straight ahead, makes the robot turn."""
TURN_STEPS = 2
"""Rotation steps taken at an obstacle (about 1.7 rad with the default robot file)."""


@dataclass
class WanderState(BehaviourState):
    """One adoption of WANDER."""

    turns_left: int = 0
    """Rotation steps still to turn away from an obstacle."""


class Wander(Behaviour):
    name = NAME
    level = "high"
    profit_centric = True
    handles_contact = True
    """A bump does not end the behaviour: next_move turns away instead."""
    State = WanderState

    def calculate_profit(self, request: ProfitRequest) -> ProfitReply:
        cells = np.asarray(request.local_cells)
        unmapped_share = float(np.count_nonzero(cells == UNMAPPED)) / cells.size
        return ProfitReply(behaviour=self.name, utility=WORTH * unmapped_share, evaluated=1,
                           extra={"unmapped_share": unmapped_share})

    def check_state(self, ctx: RobotContext, entry: StackEntry) -> Check:
        if ctx.contact:
            entry.state_as(WanderState).turns_left = TURN_STEPS
        if ctx.tick - entry.adopted_tick >= LEG_ITERATIONS:
            return Check(Outcome.SUCCESS, f"wandered {LEG_ITERATIONS} iterations")
        return CONTINUE

    def next_move(self, ctx: RobotContext, entry: StackEntry) -> Move | None:
        state = entry.state_as(WanderState)
        if state.turns_left == 0 and self._blocked_ahead(ctx):
            state.turns_left = TURN_STEPS
        if state.turns_left > 0:
            state.turns_left -= 1
            # Turn the same way for a whole adoption, left or right by the robot's id and the adoption tick.
            direction = 1 if (entry.adopted_tick + sum(map(ord, ctx.rid))) % 2 else -1
            return Move.rotate(direction)
        return Move.forward(ctx.motion.max_burst_us)

    @staticmethod
    def _blocked_ahead(ctx: RobotContext) -> bool:
        """An obstacle on the local map along the heading, up to LOOK_AHEAD_M beyond the body."""
        reach_m = ctx.motion.body_radius_m + LOOK_AHEAD_M
        cell_m = ctx.local_map.geometry.cell_m
        cos_t, sin_t = math.cos(ctx.pose.theta_rad), math.sin(ctx.pose.theta_rad)
        for step in range(1, int(reach_m / cell_m) + 1):
            x_m, y_m = ctx.pose.x_m + step * cell_m * cos_t, ctx.pose.y_m + step * cell_m * sin_t
            if bool(is_occupied(ctx.local_map.cell_value_at(x_m, y_m))):
                return True
        return False
