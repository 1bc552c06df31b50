"""The Coalition Arbiter's book: proposals, sealed bids, auctions and coalitions (3.2.1, 5.2.2).

Pure logic, no I/O: the actor hands requests in and publishes the events that
come out. Robots post proposals (fig. 5.4) and bids; matching pairs are the
potential coalitions. An auction closes when every live robot other than the
supervisor has viewed the proposal, or at the end of its expiry tick; the
potential coalitions of the closed auctions are then allocated best first by
the fitness km·m + ks·(1 − es/emax) (3.2.1), ties going to the higher bid
(first price) and then to the smaller ids. Allocating a pair purges, as in
fig. 3.2, every other bid, proposal, potential coalition and existing coalition
of the two robots, and the robots affected are named in the events.

Beyond the thesis, a new coalition may not crowd another: a potential
coalition whose supervision area is centred within 0.3 of a side of an area
that a coalition explores (after the purge of its two robots), along both axes
(``schemas.coalition.crowds``), is skipped, and an auction left unfilled that
way closes as ``crowded``. Without that rule, eight robots formed four
coalitions on nearly the same 5 m square, and half the team stood while the
other half explored the same ground.

Beyond fig. 3.2, which pairs one explorer with a supervisor, a proposal may take
``max_explorers`` > 1: the supervisor's own auction then keeps allocating its
next-best bidders in the same pass, and an explorer that leaves (or joins
another coalition) leaves only itself; the last explorer leaving dissolves the
coalition, as does the supervisor leaving. A bid counts as a view.

Everything iterates in sorted order and reads no clock, so the same requests
applied in the same order give the same book.
"""

from __future__ import annotations

import hashlib
import json
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from agora.robot_core.geometry import CELL_M
from agora.schemas.coalition import (
    ALLOCATION_RULES,
    ArbiterSummary,
    Bid,
    Coalition,
    CoalitionEvent,
    CoalitionReceipt,
    CoalitionRegion,
    LeaveRequest,
    OpenProposals,
    Proposal,
    crowds,
)
from agora.schemas.common import ErrorReply

Request = Proposal | Bid | LeaveRequest
Reply = CoalitionReceipt | ErrorReply
_KIND_RANK = {"propose": 0, "bid": 1, "leave": 2}


def request_kind(request: Request) -> str:
    if isinstance(request, Proposal):
        return "propose"
    if isinstance(request, Bid):
        return "bid"
    if isinstance(request, LeaveRequest):
        return "leave"
    raise TypeError(f"{type(request).__name__} is not an arbiter request")


REQUESTER_FIELD: dict[type, str] = {Proposal: "supervisor", Bid: "bidder", LeaveRequest: "rid"}
"""The field of each request that names the robot making it."""


def requester(request: Request) -> str:
    if isinstance(request, Proposal):
        return request.supervisor
    if isinstance(request, Bid):
        return request.bidder
    return request.rid


def request_key(request: Request) -> tuple[str, str, int]:
    """Identity of a request (idempotency): (kind, robot, seq)."""
    return request_kind(request), requester(request), request.seq


def canonical_order(request: Request) -> tuple[str, int, int]:
    """The barrier's order: robot id, then the robot's request counter (then kind)."""
    return requester(request), request.seq, _KIND_RANK[request_kind(request)]


def reference(request: Request) -> str:
    """What a request is about: the proposal id (propose, bid) or the coalition id (leave)."""
    if isinstance(request, Proposal):
        return request.proposal_id
    if isinstance(request, Bid):
        return request.proposal_id
    return request.coalition_id


@dataclass
class _Auction:
    """An open proposal: who has viewed it (and at which tick), the sealed bids by bidder."""

    proposal: Proposal
    opened_tick: int
    viewed: dict[str, int] = field(default_factory=dict)
    bids: dict[str, Bid] = field(default_factory=dict)


class CoalitionBook:
    """The arbiter's state and rules.

    ``km``, ``ks``, ``emax``: the economy's weights of the fitness (3.2.1).
    ``view_grace_ticks``: an auction closes on "all viewed" only once the last
    view is this many ticks old (0 in lockstep, where views and bids of tick k
    both reach the barrier of k; 1 running free, so a robot that views near the
    end of a tick still gets its bid in).
    ``cell_m``: the map's cell size, which turns an area's side into metres.
    """

    def __init__(self, *, km: float, ks: float, emax: float, tick: int = 0, view_grace_ticks: int = 0,
                 cell_m: float = CELL_M) -> None:
        if emax <= 0:
            raise ValueError(f"emax must be positive, got {emax}")
        if view_grace_ticks < 0:
            raise ValueError(f"view_grace_ticks must be 0 or more, got {view_grace_ticks}")
        if not cell_m > 0:
            raise ValueError(f"cell_m must be positive, got {cell_m}")
        self.km = km
        self.ks = ks
        self.emax = emax
        self.cell_m = cell_m
        self.tick = tick
        self.view_grace_ticks = view_grace_ticks
        self.alive: set[str] = set()
        self.auctions: dict[str, _Auction] = {}
        self.closed: dict[str, tuple[int, str]] = {}
        self.coalitions: dict[str, Coalition] = {}
        self.receipts: dict[tuple[str, str, int], CoalitionReceipt] = {}
        self.refused: Counter[str] = Counter()
        self.counts: Counter[str] = Counter()

    # ------------------------------------------------------------ reading

    def fitness(self, bid: Bid) -> float:
        """km·m + ks·(1 − es/emax) of the potential coalition this bid makes (3.2.1)."""
        return self.km * bid.expected_revenue + self.ks * (1.0 - bid.error_cells2 / self.emax)

    def coalition_of(self, rid: str) -> Coalition | None:
        for cid in sorted(self.coalitions):
            c = self.coalitions[cid]
            if rid == c.supervisor or rid in c.members:
                return c
        return None

    def view(self, rid: str, *, considering: bool = True) -> OpenProposals:
        """The open proposals and coalitions; notes that ``rid`` has viewed each proposal it did not post
        (only when it is ``considering`` them, i.e. evaluating its behaviours)."""
        for pid in sorted(self.auctions) if considering else ():
            auction = self.auctions[pid]
            if rid != auction.proposal.supervisor:
                auction.viewed.setdefault(rid, self.tick)
        return OpenProposals(tick=self.tick, proposals=[self.auctions[p].proposal for p in sorted(self.auctions)],
                             coalitions=[self.coalitions[c] for c in sorted(self.coalitions)])

    def crowded_by(self, region: CoalitionRegion, *, purged: Iterable[str] = ()) -> Coalition | None:
        """The first coalition whose area ``region`` crowds, once the coalitions of ``purged`` robots are gone."""
        purged = set(purged)
        for cid in sorted(self.coalitions):
            c = self.coalitions[cid]
            survives = c.supervisor not in purged and not set(c.members) <= purged
            if survives and crowds(region, c.region, cell_m=self.cell_m):
                return c
        return None

    def previous(self, request: Request) -> CoalitionReceipt | None:
        """The receipt of this very request if it was applied before (a resend)."""
        return self.receipts.get(request_key(request))

    def summary(self) -> ArbiterSummary:
        return ArbiterSummary(tick=self.tick, proposals=self.counts["propose"], bids=self.counts["bid"],
                              formed=self.counts["formed"], dissolved=self.counts["dissolved"],
                              unfilled=self.counts["unfilled"], crowded=self.counts["crowded"],
                              refused=dict(sorted(self.refused.items())),
                              open_proposals=len(self.auctions), coalitions=len(self.coalitions))

    def digest(self) -> str:
        """sha256 of the whole state, to compare two runs."""
        state = {
            "tick": self.tick,
            "alive": sorted(self.alive),
            "auctions": {pid: {"opened": a.opened_tick, "viewed": dict(sorted(a.viewed.items())),
                               "bids": {b: [x.seq, x.value, x.expected_revenue, x.error_cells2]
                                        for b, x in sorted(a.bids.items())}}
                         for pid, a in sorted(self.auctions.items())},
            "closed": {pid: list(v) for pid, v in sorted(self.closed.items())},
            "coalitions": {cid: [c.supervisor, c.members, sorted(c.shares.items()), c.formed_tick]
                           for cid, c in sorted(self.coalitions.items())},
        }
        return hashlib.sha256(json.dumps(state, sort_keys=True).encode()).hexdigest()

    # ------------------------------------------------------------ checking

    def check(self, request: Request) -> ErrorReply | None:
        """Why ``request`` would be refused against the current state, or None; changes nothing."""
        if isinstance(request, Proposal):
            return self._check_proposal(request)
        if isinstance(request, Bid):
            return self._check_bid(request)
        return self._check_leave(request)

    def _check_proposal(self, p: Proposal) -> ErrorReply | None:
        if p.allocation_rule not in ALLOCATION_RULES:
            return ErrorReply(code="unknown_rule", field="allocation_rule",
                              message=f"allocation rule {p.allocation_rule!r} is not built; "
                                      f"accepted: {', '.join(ALLOCATION_RULES)}")
        if not np.allclose(p.cov_xy_m2, p.cov_xy_m2.T):
            return ErrorReply(code="malformed", field="cov_xy_m2", message="cov_xy_m2 is not a symmetric covariance")
        if p.supervisor not in self.alive:
            return ErrorReply(code="not_alive", field="supervisor",
                              message=f"robot {p.supervisor!r} holds no liveliness token")
        coalition = self.coalition_of(p.supervisor)
        if coalition is not None:
            return ErrorReply(code="in_coalition", field="supervisor",
                              message=f"{p.supervisor} is in coalition {coalition.coalition_id}; leave it first")
        if p.expiry_tick <= self.tick:
            return ErrorReply(code="expired", field="expiry_tick",
                              message=f"expiry tick {p.expiry_tick} is not after the current tick {self.tick}")
        if p.proposal_id in self.closed:
            return ErrorReply(code="duplicate_id", field="seq",
                              message=f"proposal {p.proposal_id} was used and closed; take a new seq")
        for pid in sorted(self.auctions):
            if self.auctions[pid].proposal.supervisor == p.supervisor:
                return ErrorReply(code="already_proposed", field="supervisor",
                                  message=f"{p.supervisor} already has proposal {pid} open")
        return None

    def _check_bid(self, b: Bid) -> ErrorReply | None:
        if b.bidder not in self.alive:
            return ErrorReply(code="not_alive", field="bidder", message=f"robot {b.bidder!r} holds no liveliness "
                                                                        "token")
        if b.proposal_id in self.closed:
            tick, reason = self.closed[b.proposal_id]
            return ErrorReply(code="expired", field="proposal_id",
                              message=f"the auction for {b.proposal_id} ended at tick {tick} ({reason})")
        auction = self.auctions.get(b.proposal_id)
        if auction is None:
            return ErrorReply(code="unknown_proposal", field="proposal_id",
                              message=f"no open proposal {b.proposal_id!r}")
        if auction.proposal.supervisor == b.bidder:
            return ErrorReply(code="own_proposal", field="bidder",
                              message=f"{b.bidder} cannot bid on its own proposal {b.proposal_id}")
        if b.bidder in auction.bids:
            return ErrorReply(code="already_bid", field="bidder",
                              message=f"{b.bidder} already bid on {b.proposal_id}; bids are sealed and single")
        return None

    def _check_leave(self, leave: LeaveRequest) -> ErrorReply | None:
        c = self.coalitions.get(leave.coalition_id)
        if c is None:
            return ErrorReply(code="not_member", field="coalition_id",
                              message=f"there is no coalition {leave.coalition_id!r}")
        if leave.rid != c.supervisor and leave.rid not in c.members:
            return ErrorReply(code="not_member", field="rid",
                              message=f"{leave.rid} is not in coalition {leave.coalition_id}")
        return None

    def admit(self, request: Request, staged: Iterable[Request]) -> ErrorReply | None:
        """Lockstep staging: refuse what the committed state or an earlier staged request rules out.

        A refusal is counted; an admitted request is staged by the caller and applied at the barrier.
        """
        error = self.check(request) or _staged_conflict(request, staged)
        if error is not None:
            self.refused[error.code] += 1
        return error

    # ------------------------------------------------------------ changing

    def apply(self, request: Request) -> tuple[Reply, list[CoalitionEvent]]:
        """Apply one request now: its reply and the events it caused (a resend changes nothing)."""
        previous = self.previous(request)
        if previous is not None:
            return previous, []
        error = self.check(request)
        if error is not None:
            self.refused[error.code] += 1
            return error, []
        kind = request_kind(request)
        events: list[CoalitionEvent] = []
        if isinstance(request, Proposal):
            self.auctions[request.proposal_id] = _Auction(request, opened_tick=self.tick)
        elif isinstance(request, Bid):
            auction = self.auctions[request.proposal_id]
            auction.bids[request.bidder] = request
            auction.viewed.setdefault(request.bidder, self.tick)  # a bidder has seen what it bids on
        else:
            c = self.coalitions[request.coalition_id]
            reason = "supervisor_left" if request.rid == c.supervisor else "explorer_left"
            events = self._remove_member(c, request.rid, reason=reason)
        self.counts[kind] += 1
        receipt = CoalitionReceipt(kind=kind, rid=requester(request), seq=request.seq, ref=reference(request),
                                   status="accepted", tick=self.tick)
        self.receipts[request_key(request)] = receipt
        return receipt, events

    def robot_alive(self, rid: str) -> None:
        self.alive.add(rid)

    def robot_gone(self, rid: str) -> list[CoalitionEvent]:
        """A robot's token is gone: its proposals, bids and coalitions go, and its partners are told.
        Its receipts go too: its run has ended, and a restarted robot's requests are new ones (kept only
        for live robots, the receipts stay bounded however many robots come and go)."""
        self.alive.discard(rid)
        self.receipts = {key: receipt for key, receipt in self.receipts.items() if key[1] != rid}
        return self._purge(rid, reason="robot_gone", keep="")

    def end_tick(self, tick: int) -> list[CoalitionEvent]:
        """The end of ``tick``: close the auctions due, allocate their coalitions (fig. 3.2), go to tick + 1."""
        self.tick = tick
        events = self._allocate(tick)
        self.tick = tick + 1
        return events

    def _allocate(self, tick: int) -> list[CoalitionEvent]:
        closing = {pid: self._closing_reason(self.auctions[pid]) for pid in sorted(self.auctions)}
        closing = {pid: reason for pid, reason in closing.items() if reason}
        auctions = {pid: self.auctions.pop(pid) for pid in closing}
        for pid, reason in closing.items():
            self.closed[pid] = (tick, reason)
        queue = sorted(((pid, bid) for pid, a in auctions.items() for bid in a.bids.values()),
                       key=lambda pb: (-self.fitness(pb[1]), -pb[1].value, pb[0], pb[1].bidder))
        events: list[CoalitionEvent] = []
        filled: set[str] = set()
        crowded: set[str] = set()
        while queue:
            pid, bid = queue.pop(0)
            proposal = auctions[pid].proposal
            supervisor, explorer = proposal.supervisor, bid.bidder
            if pid not in self.coalitions and self.crowded_by(proposal.region, purged={supervisor, explorer}):
                crowded.add(pid)
                continue
            events += self._purge(explorer, reason="joined_another", keep="")
            events += self._purge(supervisor, reason="joined_another", keep=pid)
            coalition = self.coalitions.get(pid)
            if coalition is None:
                coalition = Coalition(coalition_id=pid, supervisor=supervisor, members=[explorer],
                                      shares={explorer: bid.value}, region=proposal.region, formed_tick=tick)
                kind = "formed"
                self.counts["formed"] += 1
            else:
                shares = dict(sorted({**coalition.shares, explorer: bid.value}.items()))
                coalition = Coalition(coalition_id=pid, supervisor=supervisor, members=sorted(shares), shares=shares,
                                      region=proposal.region, formed_tick=coalition.formed_tick)
                kind = "joined"
            self.coalitions[pid] = coalition
            filled.add(pid)
            events.append(_event(kind, coalition, reason="allocated", cause=explorer, tick=tick,
                                 affected=[supervisor, *coalition.members]))
            full = len(coalition.members) >= proposal.max_explorers
            robots = {supervisor, explorer}
            queue = [(p, b) for p, b in queue
                     if not (b.bidder in robots
                             or (auctions[p].proposal.supervisor == explorer)
                             or (auctions[p].proposal.supervisor == supervisor and (p != pid or full)))]
        for pid in sorted(set(auctions) - filled):
            a = auctions[pid]
            self.counts["unfilled"] += 1
            reason = closing[pid]
            if pid in crowded:
                self.counts["crowded"] += 1
                reason = "crowded"
            events.append(CoalitionEvent(kind="unfilled", coalition_id=pid, supervisor=a.proposal.supervisor,
                                         members=[], region=a.proposal.region, reason=reason,
                                         affected=sorted({a.proposal.supervisor, *a.bids}), tick=tick))
        return events

    def _closing_reason(self, auction: _Auction) -> str:
        if auction.proposal.expiry_tick <= self.tick:
            return "expired"
        others = self.alive - {auction.proposal.supervisor}
        last = self.tick - self.view_grace_ticks
        if all(r in auction.viewed and auction.viewed[r] <= last for r in others):
            return "all_viewed"
        return ""

    def _purge(self, rid: str, *, reason: str, keep: str) -> list[CoalitionEvent]:
        """Remove every bid, proposal and coalition of ``rid`` except proposal/coalition ``keep``."""
        events: list[CoalitionEvent] = []
        for pid in sorted(self.auctions):
            a = self.auctions[pid]
            a.bids.pop(rid, None)
            if a.proposal.supervisor == rid and pid != keep:
                del self.auctions[pid]
                self.closed[pid] = (self.tick, reason)
                self.counts["unfilled"] += 1
                events.append(CoalitionEvent(kind="unfilled", coalition_id=pid, supervisor=rid, members=[],
                                             region=a.proposal.region, reason=reason, cause=rid,
                                             affected=sorted({rid, *a.bids}), tick=self.tick))
        for cid in sorted(self.coalitions):
            c = self.coalitions[cid]
            if cid != keep and (rid == c.supervisor or rid in c.members):
                events += self._remove_member(c, rid, reason=reason)
        return events

    def _remove_member(self, c: Coalition, rid: str, *, reason: str) -> list[CoalitionEvent]:
        """A supervisor leaving ends the coalition; so does its last explorer; others just leave it."""
        everyone = [c.supervisor, *c.members]
        if rid == c.supervisor or c.members == [rid]:
            del self.coalitions[c.coalition_id]
            self.counts["dissolved"] += 1
            ended = Coalition(coalition_id=c.coalition_id, supervisor=c.supervisor, members=[], shares={},
                              region=c.region, formed_tick=c.formed_tick)
            return [_event("dissolved", ended, reason=reason, cause=rid, tick=self.tick, affected=everyone)]
        shares = {m: s for m, s in c.shares.items() if m != rid}
        smaller = Coalition(coalition_id=c.coalition_id, supervisor=c.supervisor, members=sorted(shares),
                            shares=shares, region=c.region, formed_tick=c.formed_tick)
        self.coalitions[c.coalition_id] = smaller
        return [_event("left", smaller, reason=reason, cause=rid, tick=self.tick, affected=everyone)]


def _event(kind: str, c: Coalition, *, reason: str, cause: str, tick: int, affected: list[str]) -> CoalitionEvent:
    return CoalitionEvent(kind=kind, coalition_id=c.coalition_id, supervisor=c.supervisor, members=list(c.members),
                          region=c.region, reason=reason, cause=cause, affected=sorted(set(affected)),
                          shares=dict(sorted(c.shares.items())), tick=tick)


def _staged_conflict(request: Request, staged: Iterable[Request]) -> ErrorReply | None:
    """What an earlier request staged in the same tick rules out (one proposal, one bid per proposal)."""
    for other in staged:
        if isinstance(request, Proposal) and isinstance(other, Proposal) and other.supervisor == request.supervisor:
            return ErrorReply(code="already_proposed", field="supervisor",
                              message=f"{request.supervisor} already staged proposal {other.proposal_id} this tick")
        if (isinstance(request, Bid) and isinstance(other, Bid) and other.bidder == request.bidder
                and other.proposal_id == request.proposal_id):
            return ErrorReply(code="already_bid", field="bidder",
                              message=f"{request.bidder} already staged a bid on {request.proposal_id} this tick")
    return None
