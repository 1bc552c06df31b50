"""What a robot knows of its team (agents/robot/team.py): nothing it reads from the mesh is trusted blindly."""

from __future__ import annotations

import math

import numpy as np

from agora.agents.robot.services import ServiceClient
from agora.agents.robot.team import Team
from agora.agents.runtime import keys
from agora.schemas.common import PoseData
from agora.schemas.mapping import TeamState
from agora.schemas.robot import RobotState
from tests.agents.robot_parts import ScriptedService


def _state(rid: str, x_m: float, y_m: float, **fields) -> RobotState:
    return RobotState(rid=rid, tick=1, pose=PoseData(x_m=x_m, y_m=y_m, theta_rad=0.0), cov_xy_m2=np.zeros((2, 2)),
                      error_cells2=0.0, behaviour="AVAILABLE", **fields)


async def test_gone_robots_and_impossible_positions_are_left_out_and_the_last_team_is_kept():
    service = ScriptedService()
    service.answer(keys.TEAM, TeamState(robots=[_state("r1", 1.0, 1.0), _state("r2", 2.0, 3.0),
                                                _state("r3", 40.0, 1.0), _state("r4", math.inf, 1.0),
                                                _state("r5", 4.0, 4.0, stopped=True),
                                                _state("r6", 5.0, 5.0, is_at_destination=True),
                                                _state("r7", 6.0, 6.0)], gone=["r7"]))
    team = Team(ServiceClient(service, rid="r1", timeout_s=1.0), rid="r1")
    others = await team.refresh(env_m=10.08)
    assert others == [("r2", 2.0, 3.0), ("r5", 4.0, 4.0), ("r6", 5.0, 5.0)]
    assert team.standing() == frozenset({"r5", "r6"}) and "r1" in team.states
    assert await team.refresh(env_m=10.08) == []  # the team service went away: plan around nobody...
    assert sorted(team.states) == ["r1", "r2", "r5", "r6"]  # ...but remember who was there
