"""The robot's COLLABORATION mode (5.2.2, 5.2.3, fig. 5.5): coalition membership as a component.

Each iteration the robot reads the committed coalitions from the arbiter and
follows them (a supervisor pushes SUPERVISION; an explorer that just joined
re-considers everything), gives its behaviours the coalition, the supervisor's
reported state, what the camera showed and the trail a loop close adjusts,
evaluates behaviours as fig. 5.5 does (the independent reserve first, then a
proposal and a bid), and closes its loop when CLOSE_LOOP saw the supervisor.
A free robot busy with a behaviour still bids on new proposals.

The robot actor holds one :class:`Collaboration` in COLLABORATION mode; it holds the
:class:`~agora.agents.robot.coalition_member.CoalitionMember` (coalition, trail, loop
closes) and the robot's open proposal, and takes everything else it needs as arguments.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from agora.agents.robot.coalition_member import CoalitionMember
from agora.agents.robot.services import ServiceClient
from agora.agents.runtime import keys
from agora.robot_core.behaviours.base import LEAVE_KEY, RobotContext
from agora.robot_core.behaviours.close_loop import MIN_TRAIL_SCANS
from agora.robot_core.behaviours.names import BehaviourName
from agora.robot_core.collaboration import MAX_PROPOSER_ERROR, RETRY_TICKS, bids_for, evaluate_collaboration
from agora.robot_core.control import BehaviourControl
from agora.robot_core.geometry import Pose, in_square
from agora.robot_core.local_map import LocalMap
from agora.robot_core.loop_closing import worth_closing
from agora.schemas.coalition import Bid, CoalitionReceipt, LeaveRequest, Proposal
from agora.schemas.compute import NavigationData, ProfitReply, ProfitRequest
from agora.schemas.mapping import LocalMapSubmission
from agora.schemas.robot import RobotSighting, RobotState

log = logging.getLogger(__name__)
COLLABORATION_BEHAVIOURS = (BehaviourName.SUPERVISION, BehaviourName.CLOSE_LOOP, BehaviourName.RECONNAISSANCE)
WIDE_REQUESTS = (BehaviourName.SUPERVISION, BehaviourName.WIDE_AREA_EXPLORATION)
"""Behaviours whose profit requests carry the wide-area grid that proposals and bids are estimated on."""
MAX_TRAVEL_LEGS = 20
"""An explorer that cannot reach its supervision area in this many FOLLOW_PATH legs leaves the coalition."""
LEAVE_AFTER_IDLE = 5
"""An explorer with nothing to do in its supervision area for this many iterations leaves the coalition."""
ERROR_LIMIT_IN_COALITION = 3.0
"""An explorer keeps going up to this many times emax: closing its loop will take the error back."""


def independent_requests(requests: list[ProfitRequest]) -> list[ProfitRequest]:
    """INDEPENDENT mode: the collaboration behaviours cannot apply."""
    return [r for r in requests if r.behaviour not in COLLABORATION_BEHAVIOURS]


@dataclass(frozen=True)
class ClosedLoop:
    """What a loop close changed (5.2.3): the robot takes on the pose, covariance and map, and queues the maps."""

    pose: Pose
    cov: np.ndarray
    local_map: LocalMap
    updates: list[LocalMapSubmission]


class Collaboration:
    """One robot's part in COLLABORATION mode."""

    def __init__(self, client: ServiceClient, member: CoalitionMember, *, explorers: int, emax: float,
                 lockstep: bool = True) -> None:
        """lockstep: the robot and the arbiter count the same ticks; running free they do not, and a proposal
        is dated by the arbiter's tick (the one its last view reported), which is what it expires by."""
        self.client = client
        self.lockstep = lockstep
        self.member = member
        self.rid = member.rid
        self.explorers = explorers
        """How many explorers this robot's proposals take as supervisor (fig. 3.2 pairs one)."""
        self.emax = emax
        self.proposal: tuple[str, int] | None = None
        """This robot's open proposal (id, expiry tick of the arbiter)."""
        self.propose_after = 0
        """No new proposal before this tick (one expired unanswered)."""
        self.coalition_id: str | None = None
        """The coalition the behaviour stack was last adjusted to."""
        self.travel_legs = 0
        """FOLLOW_PATH legs pushed to reach the current coalition's supervision area."""

    def arbiter_tick(self, tick: int) -> int:
        """The arbiter's tick now, as well as the robot knows it: its own in lockstep, else the last view's."""
        view = self.member.view
        return tick if self.lockstep or view is None else view.tick

    # ------------------------------------------------------------ model: what the behaviours see

    async def context(self, tick: int, *, sightings: list[RobotSighting], team: dict[str, RobotState],
                      considering: bool) -> dict[str, Any]:
        """The RobotContext fields of collaboration, after reading the arbiter.

        considering: the robot is about to evaluate its behaviours, or is free to bid while it goes on.
        """
        member = self.member
        await member.refresh(self.client, considering=considering)
        if self.proposal is not None:
            pid, expiry = self.proposal
            view = member.view
            still_open = view is not None and any(p.proposal_id == pid for p in view.proposals)
            if member.coalition is not None or (not still_open and self.arbiter_tick(tick) > expiry):
                if member.coalition is None:
                    self.propose_after = tick + RETRY_TICKS
                self.proposal = None
        taken = [c.region for c in member.view.coalitions] if member.view is not None else []
        fields: dict[str, Any] = {"coalition": member.coalition, "sightings": list(sightings), "taken_areas": taken,
                                  "supervisor_state": member.supervisor_state(team)}
        arrays = member.trail_arrays()
        if arrays is not None:
            fields.update(trail_poses=arrays[0], trail_covs=arrays[1], trail_cells=arrays[2])
        return fields

    # ------------------------------------------------------------ plan

    def follow(self, ctx: RobotContext, control: BehaviourControl, *, cov: np.ndarray, robot_toml: str) -> bool:
        """A coalition formed or ended since the last iteration: adjust the behaviour stack (5.2.2). The
        supervisor came into view while CLOSE_LOOP drives or searches: CLOSE_LOOP takes over.

        Returns True when the coalition changed: iterations idle before it do not count against the new one
        (an explorer that joined while idle otherwise left again on the next iteration)."""
        supervisor = ctx.coalition.supervisor if ctx.role == "explorer" and ctx.coalition else ""
        seen = [s for s in ctx.sightings if s.rid == supervisor]
        if seen and not control.unwind_to(ctx, BehaviourName.CLOSE_LOOP, "the supervisor is in view"):
            # A landmark in view is used whenever it shows, once the path since the last one is long
            # enough to be worth adjusting and the landmark accurate enough: CLOSE_LOOP, pushed here,
            # takes its views (it is also what goes looking for it).
            state = ctx.supervisor_state
            if (state is not None and state.is_at_destination and len(self.member.trail) >= MIN_TRAIL_SCANS
                    and worth_closing(cov, state.cov_xy_m2, robot_toml, heading_rad=ctx.pose.theta_rad,
                                      cell_m=self.member.cell_m)):
                control.push(ctx, BehaviourName.CLOSE_LOOP, "the supervisor is in view")
        current = ctx.coalition.coalition_id if ctx.coalition else None
        if current == self.coalition_id:
            return False
        self.coalition_id = current
        self.travel_legs = 0
        control.reset(ctx, f"coalition {current or 'ended'}")
        if ctx.role == "supervisor":
            control.push(ctx, BehaviourName.SUPERVISION, f"supervising coalition {current}")
        return True

    def requests(self, ctx: RobotContext, requests: list[ProfitRequest]) -> list[ProfitRequest]:
        """The profit requests that can apply, given the robot's role and its open proposal."""
        skip = set()
        if ctx.role:
            skip.add(BehaviourName.SUPERVISION)
        if ctx.role != "explorer":
            skip.add(BehaviourName.CLOSE_LOOP)
        if ctx.tick < self.propose_after or self.proposal is not None:
            skip.add(BehaviourName.SUPERVISION)
        return [r for r in requests if r.behaviour not in skip]

    def choose(self, ctx: RobotContext, control: BehaviourControl, requests: list[ProfitRequest],
               replies: list[ProfitReply], *, idle_ticks: int) -> None:
        """Fig. 5.5: the reserve, then a proposal or a bid; an explorer may leave its coalition."""
        member = self.member
        wide = next((r for r in requests if r.behaviour in WIDE_REQUESTS), None)
        may_propose = self.proposal is None and ctx.tick >= self.propose_after
        outside = None
        if ctx.role == "explorer" and ctx.coalition is not None:
            region = ctx.coalition.region
            square = (region.centre_x_m, region.centre_y_m, region.side_cells * ctx.local_map.geometry.cell_m)
            if not in_square((ctx.pose.x_m, ctx.pose.y_m), square):
                outside = (region.centre_x_m, region.centre_y_m)
        evaluation = evaluate_collaboration(
            role=ctx.role, replies=replies, request=wide, view=member.view, tick=self.arbiter_tick(ctx.tick),
            seq=member.seq + 1,
            may_propose=may_propose, bid_on=member.bid_on, outside_region=outside,
            avoid=member.areas_to_avoid(ctx.tick), max_explorers=self.explorers)
        self._send_requests(ctx, evaluation.requests)
        if evaluation.leave and ctx.coalition is not None and idle_ticks >= LEAVE_AFTER_IDLE:
            member.left_area((ctx.coalition.region.centre_x_m, ctx.coalition.region.centre_y_m), ctx.tick)
            self._ask_to_leave(ctx, ctx.coalition.coalition_id)
        if evaluation.travel_to is not None and self.travel_legs < MAX_TRAVEL_LEGS:
            self.travel_legs += 1
            control.push(ctx, BehaviourName.FOLLOW_PATH, "to the supervision area",
                         navigation=NavigationData(target_point=evaluation.travel_to,
                                                   navigation_type="follow_path", leeway_m=0.5))
            return
        if evaluation.travel_to is not None and ctx.coalition is not None:
            member.left_area(evaluation.travel_to, ctx.tick)  # out of reach: nothing to do there either
            self._ask_to_leave(ctx, ctx.coalition.coalition_id)
        control.choose(ctx, [evaluation.adopt] if evaluation.adopt is not None else [])

    def bid_while_busy(self, ctx: RobotContext, control: BehaviourControl) -> None:
        """A free robot that did not evaluate its behaviours this iteration still bids on new proposals.

        Proposals stay open a few ticks, and a trip can take many more: without this, a robot whose
        error grows on a long trip would never see the landmark that could take it back.
        """
        member = self.member
        if member.view is None or ctx.coalition is not None:
            return
        if not any(p.supervisor != self.rid and p.proposal_id not in member.bid_on for p in member.view.proposals):
            return  # nothing new to bid on: spare building the requests
        requests = self.requests(ctx, control.profit_requests(ctx))
        wide = next((r for r in requests if r.behaviour in WIDE_REQUESTS), None)
        if wide is not None:
            self._send_requests(ctx, bids_for(wide, member.view, seq=member.seq + 1, already=member.bid_on,
                                              avoid=member.areas_to_avoid(ctx.tick))[:1])

    def _send_requests(self, ctx: RobotContext, requests: Sequence[Proposal | Bid]) -> None:
        member = self.member
        for request in requests:
            member.seq = max(member.seq, request.seq)
            if isinstance(request, Proposal):
                log.debug("%s tick %d: propose %s at (%.2f, %.2f), supervisor cost %.3f", self.rid, ctx.tick,
                          request.proposal_id, request.region.centre_x_m, request.region.centre_y_m,
                          request.supervisor_cost)
                self.proposal = (request.proposal_id, request.expiry_tick)
                ctx.outbox.append((keys.coalition_request(self.rid, "propose"), request))
            else:
                log.debug("%s tick %d: bid %.3f on %s", self.rid, ctx.tick, request.value, request.proposal_id)
                member.bid_on.add(request.proposal_id)
                ctx.outbox.append((keys.coalition_request(self.rid, "bid"), request))

    def leave_if_asked(self, ctx: RobotContext) -> None:
        """A behaviour gave up on the coalition (a supervisor that stood too long, an explorer
        that lost its supervisor): tell the arbiter, which frees the partners too."""
        coalition = ctx.memory.pop(LEAVE_KEY, "")
        member = self.member
        if not coalition or member.coalition is None or member.coalition.coalition_id != coalition:
            return
        self._ask_to_leave(ctx, coalition)

    def _ask_to_leave(self, ctx: RobotContext, coalition_id: str) -> None:
        ctx.outbox.append((keys.coalition_request(self.rid, "leave"), self._leave_request(coalition_id)))

    def _leave_request(self, coalition_id: str) -> LeaveRequest:
        return LeaveRequest(rid=self.rid, seq=self.member.next_seq(), coalition_id=coalition_id)

    # ------------------------------------------------------------ act: closing the loop (5.2.3)

    def close_loop(self, ctx: RobotContext, supervisor: str, views: list[tuple[RobotSighting, Pose]], *,
                   team: dict[str, RobotState], pose: Pose, cov: np.ndarray, current: LocalMap,
                   seq: int) -> ClosedLoop | None:
        """CLOSE_LOOP saw the supervisor: correct, adjust and redraw (the robot resubmits the maps)."""
        member = self.member
        state = team.get(supervisor)
        if state is None:
            return None
        new_pose, new_cov, redrawn, updates = member.close_loop(tick=ctx.tick, views=views, supervisor=state,
                                                                pose=pose, cov=cov, current=current, seq=seq)
        member.start_trail(-1, new_pose, new_cov)
        if member.coalition is not None:
            # Coalitions are short-lived (3.2.1): the loop is closed, both robots are free again.
            self._ask_to_leave(ctx, member.coalition.coalition_id)
        last = member.loops[-1]
        log.info("%s tick %d: closed the loop on %s: error %.1f -> %.1f cells^2 over %d scans, %d maps resubmitted",
                 self.rid, ctx.tick, supervisor, last.error_before_cells2, last.error_after_cells2, last.scans,
                 last.maps)
        return ClosedLoop(pose=new_pose, cov=new_cov, local_map=redrawn, updates=updates)

    # ------------------------------------------------------------ check stop

    def waiting_as_landmark(self, error_cells2: float, team: dict[str, RobotState]) -> bool:
        """An idle robot accurate enough to supervise keeps offering itself while a partner may still need it."""
        if error_cells2 > MAX_PROPOSER_ERROR * self.emax:
            return False
        return any(not state.stopped for rid, state in team.items() if rid != self.rid)

    def may_go_on_above_emax(self, error_cells2: float) -> bool:
        """An explorer above emax goes on: its loop close will bring the error back."""
        coalition = self.member.coalition
        return (coalition is not None and coalition.supervisor != self.rid
                and error_cells2 <= ERROR_LIMIT_IN_COALITION * self.emax)

    async def leave_when_stopping(self, tick: int, reason: str) -> None:
        """A robot that stops for good leaves its coalition: its partners would otherwise wait for it
        (a supervisor stood 350 iterations for an explorer that had stopped above the error limit)."""
        member = self.member
        if member.coalition is None:
            return
        coalition = member.coalition.coalition_id
        log.info("%s tick %d: stopped (%s), leaving coalition %s", self.rid, tick, reason, coalition)
        await self.client.ask("coalition_leave", keys.coalition_request(self.rid, "leave"),
                              self._leave_request(coalition), expected=CoalitionReceipt)
