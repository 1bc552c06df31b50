"""COLLABORATION mode's evaluateBehaviours (5.2.2, fig. 5.5): proposals and bids.

The independent behaviours are evaluated first; the best of them is the
reserve. A robot not in a coalition then makes a proposal when SUPERVISION
promises more than the reserve (it keeps to the reserve while the auction
runs), and bids on other robots' open proposals that promise it more than
exploring the same area alone. It may do both: the arbiter allocates one
coalition per robot and purges the rest (fig. 3.2). Every bidder computes its
bid the same way, rs / re: the resources the supervisor states it will spend
over those the bidder expects to spend exploring the area, so the arbiter
allocates robots by suitability rather than by bidding skill. The functions
are pure: they return the requests; the robot sends them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from agora.robot_core.behaviours.names import BehaviourName
from agora.robot_core.behaviours.supervision import partner_estimate, trip
from agora.robot_core.geometry import error_magnitude_cells2, in_square
from agora.robot_core.local_map import MapGeometry
from agora.robot_core.motion import params_from_text
from agora.robot_core.wire import pose_of
from agora.schemas.coalition import Bid, CoalitionRegion, OpenProposals, Proposal
from agora.schemas.compute import ProfitReply, ProfitRequest

PROPOSAL_TICKS = 4
"""How long a proposal stays open (arbiter ticks)."""
RETRY_TICKS = 25
"""After an unfilled proposal, wait this long before proposing again."""
MAX_PROPOSER_ERROR = 0.5
"""A robot proposes only while its error is below this fraction of emax: a landmark must be accurate."""
BID_RANGE = (0.05, 0.95)
JOIN_REACH = 2.0
"""Robots bid on supervision areas near them (a square of this many area sides around the centre):
the trip there is part of what the bid weighs."""


@dataclass(frozen=True)
class JoinEstimate:
    utility: float
    """Net profit over resources of exploring the area in the coalition (after the share)."""
    alone_utility: float
    """The same exploration without the coalition: its data at the dead-reckoned error."""
    bid: Bid


def proposal_for(request: ProfitRequest, reply: ProfitReply, *, seq: int, tick: int,
                 max_explorers: int = 1) -> Proposal | None:
    """The proposal a SUPERVISION option makes (fig. 5.4), or None if this robot should not supervise.
    max_explorers: explorers the supervisor takes (its estimate counts on one)."""
    geometry = MapGeometry(*request.geometry)
    error = error_magnitude_cells2(request.cov_xy_m2, cell_m=geometry.cell_m)
    if reply.utility <= 0.0 or reply.navigation.target_point is None or \
            error > MAX_PROPOSER_ERROR * request.economy.emax:
        return None
    x, y = reply.navigation.target_point
    return Proposal(supervisor=request.rid, seq=seq, pose=request.pose,
                    cov_xy_m2=np.asarray(request.cov_xy_m2, dtype=np.float64), error_cells2=error,
                    region=CoalitionRegion(centre_x_m=float(x), centre_y_m=float(y)),
                    expiry_tick=tick + PROPOSAL_TICKS, supervisor_cost=float(reply.extra.get("supervisor_cost", 0.0)),
                    max_explorers=max_explorers)


def join_estimate(request: ProfitRequest, proposal: Proposal, *, seq: int) -> JoinEstimate | None:
    """What joining ``proposal`` as its explorer is worth to this robot, and the bid rs/re it makes."""
    if request.wide_mapped is None:
        return None
    motion = params_from_text(request.robot_toml)
    geometry = MapGeometry(*request.geometry)
    economy = request.economy
    pose = pose_of(request.pose)
    centre_xy = (proposal.region.centre_x_m, proposal.region.centre_y_m)
    centre = geometry.index_for(*centre_xy)
    cov0 = np.asarray(request.cov_xy_m2, dtype=np.float64)
    forwards, moves, cov1 = trip(motion, cov0, (pose.x_m, pose.y_m), centre_xy)
    # The landmark is the supervisor once at the area's centre (fig. 5.6: errorAtDest), not where it proposed.
    _, _, supervisor_cov = trip(motion, np.asarray(proposal.cov_xy_m2, dtype=np.float64),
                                (proposal.pose.x_m, proposal.pose.y_m), centre_xy)
    partner = partner_estimate(request, centre, start_cov=cov1, supervisor_cov=supervisor_cov)
    if partner.gain <= 0.0:
        return None
    total_moves = moves + partner.moves
    energy = total_moves * (motion.battery_forward_j + motion.battery_idle_j)
    e0 = error_magnitude_cells2(cov0, cell_m=geometry.cell_m)
    e1 = error_magnitude_cells2(cov1, cell_m=geometry.cell_m)
    resources = (economy.kt * total_moves + economy.kb * energy / motion.battery_capacity_j
                 + economy.ke * max(e1 - e0, 0.0))
    if resources <= 0.0:
        return None
    value = float(np.clip(proposal.supervisor_cost / resources, *BID_RANGE))
    net = partner.revenue - value * partner.gain
    bid = Bid(bidder=request.rid, seq=seq, proposal_id=proposal.proposal_id, value=value,
              expected_revenue=max(partner.revenue, 0.0), error_cells2=partner.error_cells2)
    return JoinEstimate(utility=net / resources, alone_utility=(partner.revenue - partner.gain) / resources, bid=bid)


def bids_for(request: ProfitRequest, view: OpenProposals, *, seq: int, already: set[str],
             avoid: Sequence[tuple[float, float]] = ()) -> list[Bid]:
    """Bids on the open proposals worth joining (considerProposals), best first.

    isProposalMoreProfitableThanIndependentBehaviour compares like with like: the
    coalition against exploring the same area alone (the reserve's next target is a
    few moves, the coalition a whole area), and it must also pay at all.
    avoid: centres of supervision areas this robot left lately with nothing to do
    there; the aggregator's mapped fractions still promise work, the robot knows better.
    """
    estimates: list[JoinEstimate] = []
    here = (request.pose.x_m, request.pose.y_m)
    cell_m = request.geometry[4]
    for proposal in view.proposals:
        if proposal.supervisor == request.rid or proposal.proposal_id in already or proposal.expiry_tick < view.tick:
            continue
        region = proposal.region
        if any(math.hypot(region.centre_x_m - x, region.centre_y_m - y) < cell_m for x, y in avoid):
            continue
        reach = (region.centre_x_m, region.centre_y_m, JOIN_REACH * region.side_cells * cell_m)
        if not in_square(here, reach):
            continue  # partners come from around the supervision area: a landmark is only useful nearby
        estimate = join_estimate(request, proposal, seq=seq + len(estimates))
        if estimate is not None and estimate.utility > max(estimate.alone_utility, 0.0):
            estimates.append(estimate)
    estimates.sort(key=lambda e: -e.utility)
    return [e.bid for e in estimates]




@dataclass(frozen=True)
class Evaluation:
    """The outcome of fig. 5.5 for one iteration."""

    adopt: ProfitReply | None
    """The behaviour to adopt now (the reserve while an auction runs)."""
    requests: list[Proposal | Bid]
    """Proposals and bids to send to the arbiter."""
    leave: bool = False
    """Leave the current coalition (an explorer with nothing left to do in its supervision area)."""
    travel_to: tuple[float, float] | None = None
    """An explorer outside its supervision area with nothing to do here: drive towards the area."""


def evaluate_collaboration(*, role: str, replies: list[ProfitReply], request: ProfitRequest | None,
                           view: OpenProposals | None, tick: int, seq: int, may_propose: bool,
                           bid_on: set[str], outside_region: tuple[float, float] | None = None,
                           avoid: Sequence[tuple[float, float]] = (), max_explorers: int = 1) -> Evaluation:
    """evaluateBehaviours in COLLABORATION mode (fig. 5.5).

    replies: every profit-centric behaviour's reply this iteration.
    request: a request carrying the wide-area grid (for proposals and bids).
    may_propose: no proposal of this robot is open and its retry time has passed.
    bid_on: proposals this robot has bid on already.
    outside_region: an explorer outside its supervision area: the area's centre.
    avoid: supervision areas not to bid on (``bids_for``).
    max_explorers: explorers a proposal of this robot takes.
    """
    independent = [r for r in replies if r.behaviour != BehaviourName.SUPERVISION and r.utility > 0.0]
    reserve = max(independent, key=lambda r: r.utility, default=None)
    if role == "supervisor":
        return Evaluation(adopt=None, requests=[])
    if role == "explorer":
        # Its targets are limited to the supervision area: from outside it first drives there;
        # with nothing left to do inside, it leaves.
        if reserve is None and outside_region is not None:
            return Evaluation(adopt=None, requests=[], travel_to=outside_region)
        return Evaluation(adopt=reserve, requests=[], leave=reserve is None)
    requests: list[Proposal | Bid] = []
    reserve_utility = reserve.utility if reserve is not None else 0.0
    supervision = next((r for r in replies if r.behaviour == BehaviourName.SUPERVISION), None)
    if request is not None and may_propose and supervision is not None and supervision.utility > reserve_utility:
        proposal = proposal_for(request, supervision, seq=seq, tick=tick, max_explorers=max_explorers)
        if proposal is not None:
            requests.append(proposal)
    if request is not None and view is not None:
        # A proposer may bid on another's proposal too: the arbiter allocates the fitter of the two
        # coalitions and purges the other (fig. 3.2), so two robots proposing at once do not block each other.
        requests += bids_for(request, view, seq=seq + len(requests), already=bid_on, avoid=avoid)[:1]
    return Evaluation(adopt=reserve, requests=requests)
