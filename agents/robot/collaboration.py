"""The robot actor's COLLABORATION mode (5.2.2, 5.2.3, fig. 5.5), as a mixin of RobotActor.

Each iteration the robot reads the committed coalitions from the arbiter and
follows them (a supervisor pushes SUPERVISION; an explorer that just joined
re-considers everything), gives its behaviours the coalition, the supervisor's
reported state, what the camera showed and the trail a loop close adjusts,
evaluates behaviours as fig. 5.5 does (the independent reserve first, then a
proposal and a bid), and closes its loop when CLOSE_LOOP saw the supervisor.
A free robot busy with a behaviour still bids on new proposals.
"""

from __future__ import annotations

import dataclasses
import logging
from typing import TYPE_CHECKING, Any

from agora.agents.runtime import keys
from agora.agents.runtime.bus import BusError
from agora.drivers.base import Readings
from agora.robot_core.behaviours.base import LEAVE_KEY, RobotContext
from agora.robot_core.behaviours.close_loop import MIN_TRAIL_SCANS
from agora.robot_core.collaboration import MAX_PROPOSER_ERROR, RETRY_TICKS, bids_for, evaluate_collaboration
from agora.robot_core.geometry import Pose, in_square
from agora.robot_core.loop_closing import worth_closing
from agora.schemas.coalition import Bid, CoalitionReceipt, LeaveRequest, Proposal
from agora.schemas.compute import NavigationData, ProfitReply, ProfitRequest
from agora.schemas.robot import RobotSighting

if TYPE_CHECKING:
    from agora.agents.robot.actor import RobotActor

log = logging.getLogger(__name__)
COLLABORATION_BEHAVIOURS = ("SUPERVISION", "CLOSE_LOOP", "RECONNAISSANCE")
WIDE_REQUESTS = ("SUPERVISION", "WIDE_AREA_EXPLORATION")
"""Behaviours whose profit requests carry the wide-area grid that proposals and bids are estimated on."""
MAX_TRAVEL_LEGS = 20
"""An explorer that cannot reach its supervision area in this many FOLLOW_PATH legs leaves the coalition."""
LEAVE_AFTER_IDLE = 5
"""An explorer with nothing to do in its supervision area for this many iterations leaves the coalition."""
ERROR_LIMIT_IN_COALITION = 3.0
"""An explorer keeps going up to this many times emax: closing its loop will take the error back."""


class Collaborating:
    """Methods RobotActor uses in COLLABORATION mode (``self.member`` is set)."""

    async def _coalition_context(self: RobotActor, tick: int, readings: Readings) -> dict[str, Any]:
        """The RobotContext fields of collaboration, after reading the arbiter."""
        member = self.member
        if member is None:
            return {}
        # A robot about to evaluate its behaviours considers the open proposals (fig. 5.5); so does a
        # free robot busy with one, which may bid while it goes on (``_bid_while_busy``).
        considering = self.control.needs_evaluation() or member.coalition is None
        await member.refresh(self.bus, considering=considering, timeout_s=self.config.ask_timeout_s)
        if self.proposal is not None:
            pid, expiry = self.proposal
            view = member.view
            still_open = view is not None and any(p.proposal_id == pid for p in view.proposals)
            if member.coalition is not None or (not still_open and tick > expiry):
                if member.coalition is None:
                    self.propose_after = tick + RETRY_TICKS
                self.proposal = None
        taken = [c.region for c in member.view.coalitions] if member.view is not None else []
        fields: dict[str, Any] = {"coalition": member.coalition, "sightings": list(readings.sightings),
                                  "taken_areas": taken,
                                  "supervisor_state": member.supervisor_state(self.team_states)}
        arrays = member.trail_arrays()
        if arrays is not None:
            fields.update(trail_poses=arrays[0], trail_covs=arrays[1], trail_cells=arrays[2])
        return fields

    def _follow_coalition(self: RobotActor, ctx: RobotContext) -> None:
        """A coalition formed or ended since the last iteration: adjust the behaviour stack (5.2.2).
        The supervisor came into view while CLOSE_LOOP drives or searches: CLOSE_LOOP takes over."""
        if self.member is None:
            return
        supervisor = ctx.coalition.supervisor if ctx.role == "explorer" and ctx.coalition else ""
        seen = [s for s in ctx.sightings if s.rid == supervisor]
        if seen and not self.control.unwind_to(ctx, "CLOSE_LOOP", "the supervisor is in view"):
            # A landmark in view is used whenever it shows, once the path since the last one is long
            # enough to be worth adjusting and the landmark accurate enough: CLOSE_LOOP, pushed here,
            # takes its views (it is also what goes looking for it).
            state = ctx.supervisor_state
            if (state is not None and state.is_at_destination and len(self.member.trail) >= MIN_TRAIL_SCANS
                    and worth_closing(self.cov, state.cov_xy_m2, self.config.robot_toml,
                                      heading_rad=self.pose.theta_rad, cell_m=self.member.cell_m)):
                self.control.push(ctx, "CLOSE_LOOP", "the supervisor is in view")
        current = ctx.coalition.coalition_id if ctx.coalition else None
        previous = self.memory.get("collaboration.coalition")
        if current == previous:
            return
        self.memory["collaboration.coalition"] = current
        self.memory["collaboration.travel_legs"] = 0
        # Iterations idle before the change do not count against the new coalition: an explorer that
        # joined while idle otherwise left again on the next iteration.
        self.idle_ticks = 0
        self.control.reset(ctx, f"coalition {current or 'ended'}")
        if ctx.role == "supervisor":
            self.control.push(ctx, "SUPERVISION", f"supervising coalition {current}")

    def _profit_requests(self: RobotActor, ctx: RobotContext) -> list[ProfitRequest]:
        """Every profit-centric behaviour's request, leaving out those that cannot apply."""
        requests = self.control.profit_requests(ctx)
        if self.member is None:
            return [r for r in requests if r.behaviour not in COLLABORATION_BEHAVIOURS]
        skip = set()
        if ctx.role:
            skip.add("SUPERVISION")
        if ctx.role != "explorer":
            skip.add("CLOSE_LOOP")
        if self.tick < self.propose_after or self.proposal is not None:
            skip.add("SUPERVISION")
        return [r for r in requests if r.behaviour not in skip]

    def _choose_collaborating(self: RobotActor, ctx: RobotContext, requests: list[ProfitRequest],
                              replies: list[ProfitReply]) -> None:
        """Fig. 5.5: the reserve, then a proposal or a bid; an explorer may leave its coalition."""
        member = self.member
        assert member is not None
        wide = next((r for r in requests if r.behaviour in WIDE_REQUESTS), None)
        may_propose = self.proposal is None and ctx.tick >= self.propose_after
        outside = None
        if ctx.role == "explorer" and ctx.coalition is not None:
            region = ctx.coalition.region
            square = (region.centre_x_m, region.centre_y_m, region.side_cells * ctx.local_map.geometry.cell_m)
            if not in_square((ctx.pose.x_m, ctx.pose.y_m), square):
                outside = (region.centre_x_m, region.centre_y_m)
        evaluation = evaluate_collaboration(
            role=ctx.role, replies=replies, request=wide, view=member.view, tick=ctx.tick, seq=member.seq + 1,
            may_propose=may_propose, bid_on=member.bid_on, outside_region=outside,
            avoid=member.areas_to_avoid(ctx.tick), max_explorers=self.config.explorers)
        self._send_requests(ctx, evaluation.requests)
        if evaluation.leave and ctx.coalition is not None and self.idle_ticks >= LEAVE_AFTER_IDLE:
            member.left_area((ctx.coalition.region.centre_x_m, ctx.coalition.region.centre_y_m), ctx.tick)
            self._ask_to_leave(ctx, ctx.coalition.coalition_id)
        legs = self.memory.get("collaboration.travel_legs", 0)
        if evaluation.travel_to is not None and legs < MAX_TRAVEL_LEGS:
            self.memory["collaboration.travel_legs"] = legs + 1
            self.control.push(ctx, "FOLLOW_PATH", "to the supervision area",
                              navigation=NavigationData(target_point=evaluation.travel_to,
                                                        navigation_type="follow_path", leeway_m=0.5))
            return
        if evaluation.travel_to is not None and ctx.coalition is not None:
            member.left_area(evaluation.travel_to, ctx.tick)  # out of reach: nothing to do there either
            self._ask_to_leave(ctx, ctx.coalition.coalition_id)
        self.control.choose(ctx, [evaluation.adopt] if evaluation.adopt is not None else [])

    def _bid_while_busy(self: RobotActor, ctx: RobotContext) -> None:
        """A free robot that did not evaluate its behaviours this iteration still bids on new proposals.

        Proposals stay open a few ticks, and a trip can take many more: without this, a robot whose
        error grows on a long trip would never see the landmark that could take it back.
        """
        member = self.member
        if member is None or member.view is None or ctx.coalition is not None:
            return
        if not any(p.supervisor != self.id and p.proposal_id not in member.bid_on for p in member.view.proposals):
            return  # nothing new to bid on: spare building the requests
        wide = next((r for r in self._profit_requests(ctx) if r.behaviour in WIDE_REQUESTS), None)
        if wide is not None:
            self._send_requests(ctx, bids_for(wide, member.view, seq=member.seq + 1, already=member.bid_on,
                                              avoid=member.areas_to_avoid(ctx.tick))[:1])

    def _send_requests(self: RobotActor, ctx: RobotContext, requests: list[Proposal | Bid]) -> None:
        member = self.member
        assert member is not None
        for request in requests:
            member.seq = max(member.seq, request.seq)
            if isinstance(request, Proposal):
                log.debug("%s tick %d: propose %s at (%.2f, %.2f), supervisor cost %.3f", self.id, ctx.tick,
                          request.proposal_id, request.region.centre_x_m, request.region.centre_y_m,
                          request.supervisor_cost)
                self.proposal = (request.proposal_id, request.expiry_tick)
                ctx.outbox.append((keys.coalition_request(self.id, "propose"), request))
            else:
                log.debug("%s tick %d: bid %.3f on %s", self.id, ctx.tick, request.value, request.proposal_id)
                member.bid_on.add(request.proposal_id)
                ctx.outbox.append((keys.coalition_request(self.id, "bid"), request))

    def _leave_if_asked(self: RobotActor, ctx: RobotContext) -> None:
        """A behaviour gave up on the coalition (a supervisor that stood too long, an explorer
        that lost its supervisor): tell the arbiter, which frees the partners too."""
        coalition = self.memory.pop(LEAVE_KEY, "")
        member = self.member
        if member is None or not coalition or member.coalition is None or member.coalition.coalition_id != coalition:
            return
        self._ask_to_leave(ctx, coalition)

    async def _leave_when_stopping(self: RobotActor, tick: int) -> None:
        """A robot that stops for good leaves its coalition: its partners would otherwise wait for it
        (a supervisor stood 350 iterations for an explorer that had stopped above the error limit)."""
        member = self.member
        if member is None or member.coalition is None:
            return
        coalition = member.coalition.coalition_id
        log.info("%s tick %d: stopped (%s), leaving coalition %s", self.id, tick, self.stopped_reason, coalition)
        try:
            await self.bus.ask(keys.coalition_request(self.id, "leave"), self._leave_request(coalition),
                               expected=CoalitionReceipt, timeout_s=self.config.ask_timeout_s)
        except BusError as exc:
            log.info("%s: could not leave coalition %s (%s)", self.id, coalition, exc)

    def _ask_to_leave(self: RobotActor, ctx: RobotContext, coalition_id: str) -> None:
        ctx.outbox.append((keys.coalition_request(self.id, "leave"), self._leave_request(coalition_id)))

    def _leave_request(self: RobotActor, coalition_id: str) -> LeaveRequest:
        member = self.member
        assert member is not None
        return LeaveRequest(rid=self.id, seq=member.next_seq(), coalition_id=coalition_id)

    def _waiting_as_landmark(self: RobotActor) -> bool:
        """An idle robot accurate enough to supervise keeps offering itself while a partner may still need it."""
        if self.member is None or self.error_cells2 > MAX_PROPOSER_ERROR * self.config.economy.emax:
            return False
        return any(not state.stopped for rid, state in self.team_states.items() if rid != self.id)

    def _may_close_loop(self: RobotActor) -> bool:
        """An explorer above emax goes on: its loop close will bring the error back."""
        member = self.member
        return (member is not None and member.coalition is not None and member.coalition.supervisor != self.id
                and self.error_cells2 <= ERROR_LIMIT_IN_COALITION * self.config.economy.emax)

    def _close_loop(self: RobotActor, ctx: RobotContext, supervisor: str,
                    views: list[tuple[RobotSighting, Pose]]) -> None:
        """CLOSE_LOOP saw the supervisor: correct, adjust, redraw and resubmit (5.2.3)."""
        member = self.member
        state = self.team_states.get(supervisor)
        if member is None or state is None or self.local_map is None:
            return
        tick = ctx.tick
        pose, cov, current, updates = member.close_loop(tick=tick, views=views, supervisor=state,
                                                        pose=self.pose, cov=self.cov, current=self.local_map,
                                                        seq=self.seq)
        for submission in updates:
            submission = dataclasses.replace(submission, incarnation=self.incarnation)
            self.unacked[submission.seq] = (-1, submission)
            self.submitted_fraction[submission.seq] = self.submitted_fraction.get(submission.seq, 0.0)
        self.seq += len(updates)
        self.pose, self.cov, self.local_map = pose, cov, current
        member.start_trail(-1, pose, cov)
        self.bumps.clear()  # placed in the frame the correction just left
        if member.coalition is not None:
            # Coalitions are short-lived (3.2.1): the loop is closed, both robots are free again.
            self._ask_to_leave(ctx, member.coalition.coalition_id)
        last = member.loops[-1]
        self.bus.publish(keys.robot_loop_close(self.id), last)
        log.info("%s tick %d: closed the loop on %s: error %.1f -> %.1f cells^2 over %d scans, %d maps resubmitted",
                 self.id, tick, supervisor, last.error_before_cells2, last.error_after_cells2, last.scans,
                 last.maps)

    def _resubmit_plain(self: RobotActor, submission) -> None:
        """An update the aggregator had nothing to replace with: offer it as new data instead."""
        plain = dataclasses.replace(submission, seq=self.seq, updated=False)
        self.unacked[self.seq] = (-1, plain)
        self.seq += 1
