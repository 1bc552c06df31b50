"""The Coalition Arbiter actor (3.2.1, fig. 3.1; 5.2.2).

Serves ``coalitions/{propose,bid,leave,view,summary}``, publishes every change
of a coalition on ``coalitions/events`` (the robots affected are named in the
event) and watches the robots' liveliness: a robot whose token goes loses its
proposals, bids and coalitions, and its partners are told.

In lockstep, proposals, bids and leave requests received during tick k are
checked against the state committed at the end of tick k−1, staged, and
applied at the barrier (``clock/commit/{id}``) in canonical order (robot id,
then the robot's request counter), after which the auctions due are closed and
allocated; views during tick k read the committed state. Robots that went
away during tick k are removed at that barrier too. So the outcome does not
depend on the order in which requests arrive. Running free, requests apply at
once and the arbiter's own clock (``tick_period_s``) ends its ticks; an auction
that every robot has viewed closes ``view_grace_s`` after the last view, so the
viewer's bid still gets in.
"""

from __future__ import annotations

import asyncio
import dataclasses
import logging
import math
from collections.abc import Iterable

from agora.agents.arbiter.book import (
    REQUESTER_FIELD,
    CoalitionBook,
    Request,
    canonical_order,
    reference,
    request_key,
    requester,
)
from agora.agents.runtime import keys
from agora.agents.runtime.actor import Actor
from agora.agents.runtime.transport import Bus
from agora.robot_core.geometry import CELL_M
from agora.schemas.coalition import (
    ArbiterSummary,
    Bid,
    CoalitionEvent,
    CoalitionReceipt,
    LeaveRequest,
    OpenProposals,
    Proposal,
    ViewRequest,
)
from agora.schemas.common import Ack, CommitRequest, ErrorReply
from agora.schemas.compute import Economy

log = logging.getLogger(__name__)


class CoalitionArbiter(Actor):
    kind = "coalition-arbiter"

    def __init__(self, bus: Bus, *, economy: Economy, lockstep: bool, actor_id: str = "coalition-arbiter",
                 tick_period_s: float = 0.5, view_grace_s: float = 0.5, cell_m: float = CELL_M) -> None:
        super().__init__(bus, actor_id)
        if tick_period_s <= 0 or view_grace_s < 0:
            raise ValueError(f"tick_period_s must be positive and view_grace_s not negative, got {tick_period_s} "
                             f"and {view_grace_s}")
        self.lockstep = lockstep
        self.tick_period_s = tick_period_s
        # Lockstep: the conductor's first tick is 1, and a tick's views and bids all reach its barrier.
        # Running free: an auction everyone has viewed stays open view_grace_s longer for the last bids.
        grace_ticks = 0 if lockstep else max(1, math.ceil(view_grace_s / tick_period_s - 1e-9))
        self.book = CoalitionBook(km=economy.km, ks=economy.ks, emax=economy.emax, tick=1 if lockstep else 0,
                                  view_grace_ticks=grace_ticks, cell_m=cell_m)
        self.staged: list[Request] = []
        self.staged_gone: set[str] = set()
        self.late_refusals = 0
        """Staged requests that an earlier request of the same barrier ruled out (logged, not answered)."""
        self.committed_tick = 0
        self.events_published = 0
        self.latest_seq: dict[str, int] = {}
        """Each live robot's highest request seq in its current run (the life of its liveliness token)."""
        self._alive_changed = asyncio.Event()

    async def on_start(self) -> None:
        b = self.bus
        # In place, not through the mailbox: a robot's departure is acted on the moment it is heard, never
        # behind queued requests (issue 26, point 11). Safe: no handler of this actor awaits mid-way.
        b.watch_liveliness(keys.alive_all("robot"), self._robot_liveliness, in_place=True)
        # The robots alive now are known before the first request is served (and before our token shows).
        for key in await b.alive(keys.alive_all("robot")):
            self.book.robot_alive(keys.last_chunk(key))
        # A request on another robot's key is refused as forged by the bus (agents/runtime/identity.py).
        b.queryable(keys.coalition_requests("propose"), self._request, expected=Proposal, sender=REQUESTER_FIELD,
                    client_chunk=1)
        b.queryable(keys.coalition_requests("bid"), self._request, expected=Bid, sender=REQUESTER_FIELD,
                    client_chunk=1)
        b.queryable(keys.coalition_requests("leave"), self._request, expected=LeaveRequest, sender=REQUESTER_FIELD,
                    client_chunk=1)
        b.queryable(keys.coalition_requests("view"), self._view, expected=ViewRequest, sender="rid", client_chunk=1)
        b.queryable(keys.COALITION_SUMMARY, self._summary)
        if self.lockstep:
            b.queryable(keys.clock_commit(self.id), self._commit, expected=CommitRequest)
        else:
            self.every(self.tick_period_s, self._end_free_tick)

    # ------------------------------------------------------------ requests

    async def _request(self, key: str, request: Request) -> CoalitionReceipt | ErrorReply:
        previous = self.book.previous(request)
        if previous is not None:
            return previous  # a resend: the original receipt, nothing changes
        rid = requester(request)
        latest = self.latest_seq.get(rid, -1)
        if request.seq < latest:
            self.book.refused["backwards"] += 1
            return ErrorReply(code="backwards", message=f"seq {request.seq} of {rid} is new but below its latest "
                              f"{latest}: a run's request counter never goes backwards", field="seq")
        if rid in self.book.alive:  # kept for live robots only: a flood of invented ids keeps nothing
            self.latest_seq[rid] = request.seq
        if not self.lockstep:
            reply, events = self.book.apply(request)
            self._publish(events)
            return reply
        key = request_key(request)
        staged = CoalitionReceipt(kind=key[0], rid=key[1], seq=key[2], ref=reference(request), status="staged",
                                  tick=self.book.tick)
        if any(request_key(s) == key for s in self.staged):
            return staged
        error = self.book.admit(request, self.staged)
        if error is not None:
            return error
        self.staged.append(request)
        return staged

    async def _view(self, _key: str, request: ViewRequest) -> OpenProposals | ErrorReply:
        return self.book.view(request.rid, considering=request.considering)

    async def _summary(self, _key: str, _request: object) -> ArbiterSummary:
        return self.summary()

    def figures(self) -> dict[str, float]:
        s = self.book.summary()
        return {"tick": float(s.tick), "coalitions": float(s.coalitions), "formed": float(s.formed),
                "dissolved": float(s.dissolved), "open_proposals": float(s.open_proposals),
                "refused": float(sum(s.refused.values()))}

    def summary(self) -> ArbiterSummary:
        s = self.book.summary()
        refused = dict(s.refused)
        if self.bus.bad_payloads:
            refused["malformed"] = refused.get("malformed", 0) + self.bus.bad_payloads
        if self.bus.forged:
            refused["forged"] = refused.get("forged", 0) + self.bus.forged
        return dataclasses.replace(s, refused=dict(sorted(refused.items())))

    # ------------------------------------------------------------ the clock

    async def _commit(self, _key: str, request: CommitRequest) -> Ack | ErrorReply:
        if request.tick < self.committed_tick:
            self.book.refused["backwards"] += 1
            return ErrorReply(code="backwards", message=f"commit of tick {request.tick}: tick "
                              f"{self.committed_tick} is committed already", field="tick")
        if request.tick == self.committed_tick:  # the conductor asking again after a late answer
            return Ack(detail=f"committed {request.tick}")
        self.committed_tick = request.tick
        self.book.tick = request.tick
        events: list[CoalitionEvent] = []
        for rid in sorted(self.staged_gone):
            events += self.book.robot_gone(rid)
        self.staged_gone.clear()
        for staged in sorted(self.staged, key=canonical_order):
            reply, caused = self.book.apply(staged)
            if isinstance(reply, ErrorReply):
                self.late_refusals += 1
                log.info("tick %d: staged %s of %s refused at the barrier: %s", request.tick,
                         request_key(staged)[0], requester(staged), reply.message)
            events += caused
        self.staged.clear()
        events += self.book.end_tick(request.tick)
        self._publish(events)
        return Ack(detail=f"committed {request.tick}")

    def _end_free_tick(self) -> None:
        self._publish(self.book.end_tick(self.book.tick))

    # ------------------------------------------------------------ liveliness

    def _robot_liveliness(self, key: str, alive: bool) -> None:
        rid = keys.last_chunk(key)
        if not alive:
            self.latest_seq.pop(rid, None)  # its run ended: a restarted robot counts from 1 again
        if alive:
            self.staged_gone.discard(rid)
            self.book.robot_alive(rid)
        elif self.lockstep:
            self.staged_gone.add(rid)
        else:
            self._publish(self.book.robot_gone(rid))
        log.info("robot %s is %s", rid, "alive" if alive else "gone")
        self._alive_changed.set()

    async def wait_for_robots(self, rids: Iterable[str], *, alive: bool = True, timeout_s: float = 10.0) -> None:
        """Until the arbiter has seen the liveliness tokens of ``rids`` appear (or, ``alive=False``, go)."""
        wanted = set(rids)

        def seen() -> bool:
            if alive:
                return wanted <= self.book.alive
            return all(rid in self.staged_gone or rid not in self.book.alive for rid in wanted)

        async def until() -> None:
            while not seen():
                self._alive_changed.clear()
                await self._alive_changed.wait()

        await asyncio.wait_for(until(), timeout_s)

    def _publish(self, events: list[CoalitionEvent]) -> None:
        for event in events:
            if event.kind in ("formed", "dissolved"):
                log.info("tick %d: coalition %s %s (%s): supervisor %s, explorers %s", event.tick,
                         event.coalition_id, event.kind, event.reason, event.supervisor, event.members)
            elif event.kind == "unfilled":
                log.debug("tick %d: proposal %s unfilled (%s)", event.tick, event.coalition_id, event.reason)
            self.bus.publish(keys.COALITION_EVENTS, event)
            self.events_published += 1
