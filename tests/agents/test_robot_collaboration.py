"""The robot's coalition membership (agents/robot/collaboration.py), against a scripted arbiter."""

from __future__ import annotations

import numpy as np

from agora.agents.robot.coalition_member import CoalitionMember
from agora.agents.robot.collaboration import ERROR_LIMIT_IN_COALITION, Collaboration
from agora.agents.robot.services import ServiceClient
from agora.agents.runtime import keys
from agora.robot_core.behaviours.base import LEAVE_KEY, RobotContext
from agora.robot_core.collaboration import RETRY_TICKS
from agora.robot_core.geometry import Pose
from agora.robot_core.local_map import LocalMap
from agora.robot_core.motion import default_robot_file, parse_robot_file
from agora.schemas.coalition import Coalition, CoalitionReceipt, CoalitionRegion, LeaveRequest, OpenProposals
from agora.schemas.common import PoseData
from agora.schemas.compute import Economy
from agora.schemas.robot import RobotState
from tests.agents.robot_parts import GEOMETRY, ScriptedService

TOML = default_robot_file().read_text(encoding="utf-8")
EMAX = 20.0
COALITION = Coalition(coalition_id="r1:1", supervisor="r1", members=["r2"], shares={"r2": 0.5},
                      region=CoalitionRegion(centre_x_m=5.0, centre_y_m=5.0), formed_tick=3)


def _explorer(service: ScriptedService) -> Collaboration:
    member = CoalitionMember(rid="r2", robot_toml=TOML, emax=EMAX, cell_m=0.02)
    return Collaboration(ServiceClient(service, rid="r2", timeout_s=1.0), member, explorers=1, emax=EMAX)


def _ctx(coalition: Coalition | None, tick: int = 10) -> RobotContext:
    return RobotContext(rid="r2", tick=tick, pose=Pose(5.0, 5.0, 0.0), cov_xy_m2=np.zeros((2, 2)), error_cells2=1.0,
                        battery=0.5, local_map=LocalMap.empty(GEOMETRY, GEOMETRY.index_for(5.0, 5.0)),
                        motion=parse_robot_file(TOML), robot_toml=TOML, economy=Economy(emax=EMAX),
                        coalition=coalition)


def _state(rid: str, *, stopped: bool = False) -> RobotState:
    return RobotState(rid=rid, tick=1, pose=PoseData(x_m=1.0, y_m=1.0, theta_rad=0.0), cov_xy_m2=np.zeros((2, 2)),
                      error_cells2=0.0, behaviour="AVAILABLE", stopped=stopped)


async def test_the_view_sets_the_coalition_and_an_unanswered_proposal_waits_before_the_next():
    service = ScriptedService()
    view = keys.coalition_request("r2", "view")
    service.answer(view, OpenProposals(tick=9, proposals=[], coalitions=[]),
                   OpenProposals(tick=10, proposals=[], coalitions=[COALITION]))
    explorer = _explorer(service)
    explorer.proposal = ("r2:1", 8)  # expired at tick 8 and no longer open
    fields = await explorer.context(9, sightings=[], team={}, considering=True)
    assert fields["coalition"] is None and explorer.proposal is None and explorer.propose_after == 9 + RETRY_TICKS
    supervisor = _state("r1")
    fields = await explorer.context(10, sightings=[], team={"r1": supervisor}, considering=False)
    assert fields["coalition"] == COALITION and fields["supervisor_state"] is supervisor
    assert [msg.considering for _, msg in service.asked] == [True, False]
    assert await explorer.context(11, sightings=[], team={}, considering=False)  # the arbiter went away...
    assert explorer.member.coalition == COALITION  # ...the robot keeps what it last knew


async def test_a_behaviour_that_gives_up_the_coalition_makes_the_robot_ask_to_leave_it_once():
    explorer = _explorer(ScriptedService())
    explorer.member.coalition = COALITION
    ctx = _ctx(COALITION)
    LEAVE_KEY.set(ctx.memory, "r9:9")  # not this robot's coalition: nothing to leave
    explorer.leave_if_asked(ctx)
    assert ctx.outbox == [] and LEAVE_KEY not in ctx.memory
    LEAVE_KEY.set(ctx.memory, "r1:1")
    explorer.leave_if_asked(ctx)
    explorer.leave_if_asked(ctx)
    assert [(key, msg.coalition_id) for key, msg in ctx.outbox] == [(keys.coalition_request("r2", "leave"), "r1:1")]


async def test_a_stopping_explorer_leaves_its_coalition_and_a_free_one_asks_nothing():
    service = ScriptedService()
    leave = keys.coalition_request("r2", "leave")
    service.answer(leave, lambda msg: CoalitionReceipt(kind="leave", rid="r2", seq=msg.seq, ref=msg.coalition_id,
                                                       status="accepted", tick=12))
    explorer = _explorer(service)
    await explorer.leave_when_stopping(12, "battery empty")
    assert service.asked == []
    explorer.member.coalition = COALITION
    await explorer.leave_when_stopping(12, "battery empty")
    assert [(key, type(msg), msg.coalition_id) for key, msg in service.asked] == [(leave, LeaveRequest, "r1:1")]


def test_above_emax_only_an_explorer_in_a_coalition_goes_on_and_only_up_to_its_limit():
    explorer = _explorer(ScriptedService())
    assert not explorer.may_go_on_above_emax(EMAX + 1)  # no coalition: its loop will not be closed
    explorer.member.coalition = COALITION
    assert explorer.may_go_on_above_emax(EMAX + 1)
    assert not explorer.may_go_on_above_emax(ERROR_LIMIT_IN_COALITION * EMAX + 0.1)
    supervisor = Collaboration(explorer.client, CoalitionMember(rid="r1", robot_toml=TOML, emax=EMAX, cell_m=0.02),
                               explorers=1, emax=EMAX)
    supervisor.member.coalition = COALITION
    assert not supervisor.may_go_on_above_emax(EMAX + 1)


def test_an_idle_accurate_robot_waits_as_a_landmark_while_a_partner_may_need_it():
    explorer = _explorer(ScriptedService())
    team = {"r2": _state("r2"), "r1": _state("r1"), "r3": _state("r3", stopped=True)}
    assert explorer.waiting_as_landmark(1.0, team)
    assert not explorer.waiting_as_landmark(EMAX, team)  # too inaccurate to supervise
    assert not explorer.waiting_as_landmark(1.0, {"r2": team["r2"], "r3": team["r3"]})  # nobody left to help
