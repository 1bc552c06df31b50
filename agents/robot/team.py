"""What a robot knows of its team (2.2.1, 5.2.2): the other robots' reported states, as the team service has them.

Each iteration the robot reads ``team`` from the aggregator (the communication hub,
3.2.1). Entries of robots the service marks gone are left out, and so is any entry no
robot could have sent (a position off the floor or not finite): the mesh is not trusted.
Without an answer the robot keeps the last states it had and plans around nobody.
"""

from __future__ import annotations

import logging
import math

from agora.agents.robot.services import ServiceClient, Unanswered
from agora.agents.runtime import keys
from agora.schemas.mapping import TeamRequest, TeamState
from agora.schemas.robot import RobotState

log = logging.getLogger(__name__)
TEAM_MARGIN_M = 0.5
"""A team entry this far off the floor (or not finite) is ignored: no robot stands there."""


class Team:
    """The team as one robot last read it."""

    def __init__(self, client: ServiceClient, *, rid: str) -> None:
        self.client = client
        self.rid = rid
        self.states: dict[str, RobotState] = {}
        """Every usable robot's latest state (this robot's own included), by robot id."""

    async def refresh(self, *, env_m: float) -> list[tuple[str, float, float]]:
        """Read the team; the other robots' (id, x, y) [m], or none when the service does not answer."""
        team = await self.client.ask("team", keys.TEAM, TeamRequest(rid=self.rid), expected=TeamState,
                                     then="planning around nobody")
        if isinstance(team, Unanswered):
            return []
        gone = set(team.gone)
        usable = [s for s in team.robots if s.rid not in gone and self.usable(s, env_m=env_m)]
        self.states = {s.rid: s for s in usable}
        return [(s.rid, s.pose.x_m, s.pose.y_m) for s in usable if s.rid != self.rid]

    def usable(self, state: RobotState, *, env_m: float) -> bool:
        """Whether a team entry can be planned around: a finite position on (or just off) the floor."""
        lo, hi = -TEAM_MARGIN_M, env_m + TEAM_MARGIN_M
        x_m, y_m = state.pose.x_m, state.pose.y_m
        if math.isfinite(x_m) and math.isfinite(y_m) and lo <= x_m <= hi and lo <= y_m <= hi:
            return True
        log.debug("%s: ignoring the team entry of %s at (%g, %g) m", self.rid, state.rid, x_m, y_m)
        return False

    def others(self) -> list[RobotState]:
        """The other robots' states, in the order the service listed them."""
        return [s for rid, s in self.states.items() if rid != self.rid]

    def standing(self) -> frozenset[str]:
        """The other robots that stand still: stopped for good, or a supervisor at its post."""
        return frozenset(s.rid for s in self.others() if s.stopped or s.is_at_destination)
