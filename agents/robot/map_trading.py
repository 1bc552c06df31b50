"""The robot's map trading (2.2.4, 3.2.2): submissions kept and resent, receipts, revenue.

A robot sells the local map it leaves to the Map Aggregator. Each submission carries
(robot id, incarnation, sequence number) and is kept until its receipt comes back: one
the aggregator did not answer (no responder, timeout, busy) is resent after
``resend_after_ticks``; one it refused with a typed error is final and dropped (resending
it would hold back every later one). A receipt pays the revenue to the behaviour that
earned it, less what it owes others (the ``profit_allocated`` handlers, 4.2.5); an
update the aggregator had nothing to replace with is offered again as new data.
"""

from __future__ import annotations

import dataclasses
import logging
from collections import Counter

from agora.agents.robot.services import Failure, ServiceClient, Unanswered
from agora.agents.runtime import keys
from agora.robot_core.behaviours.base import Handlers
from agora.robot_core.behaviours.names import BehaviourName
from agora.robot_core.cells import is_mapped
from agora.robot_core.local_map import LocalMap
from agora.robot_core.map_keeping import submission_of
from agora.schemas.mapping import LocalMapSubmission, SubmissionReceipt

log = logging.getLogger(__name__)
UNSENT = -1
"""The tick a submission not sent yet (or to be sent again at once) was "sent" at."""


class MapTrader:
    """One robot's submissions to the aggregator and what they earned."""

    def __init__(self, client: ServiceClient, *, rid: str, incarnation: int, emax: float, resend_after_ticks: int,
                 handlers: Handlers) -> None:
        self.client = client
        self.rid = rid
        self.incarnation = incarnation
        self.emax = emax
        self.resend_after_ticks = resend_after_ticks
        self.handlers = handlers
        """The behaviours' event handlers: ``profit_allocated`` shares a receipt's revenue out (4.2.5)."""
        self.seq = 0
        """The sequence number of the next submission."""
        self.unacked: dict[int, tuple[int, LocalMapSubmission]] = {}
        """Submissions without a receipt yet, by sequence number, with the tick they were last sent."""
        self.submitted_fraction: dict[int, float] = {}
        """The fraction of each submitted local map that was mapped when handed in."""
        self.sold_maps: list[tuple[tuple[int, int], float]] = []
        """Every local-map submission that sold new data: its index and the fraction of it mapped when
        handed in (table 4.4, fig. 4.22 count local maps submitted to the aggregator)."""
        self.refused: Counter[str] = Counter()
        """Submissions the aggregator refused with a typed error (dropped, not resent), by code."""
        self.revenue = 0.0
        self.revenue_by_behaviour: dict[str, float] = {}

    def submit(self, local_map: LocalMap) -> None:
        """Queue a local map for sale (sent by :meth:`resend`); a map with nothing to sell is not queued."""
        submission = submission_of(local_map, rid=self.rid, seq=self.seq, emax=self.emax)
        if submission is None:
            return
        submission = dataclasses.replace(submission, incarnation=self.incarnation)
        self.submitted_fraction[self.seq] = float(is_mapped(local_map.grid).mean())
        self.unacked[self.seq] = (UNSENT, submission)
        self.seq += 1

    def queue_updates(self, updates: list[LocalMapSubmission]) -> None:
        """Queue a loop close's redrawn maps (numbered from :attr:`seq` by their maker, 5.2.3)."""
        for submission in updates:
            submission = dataclasses.replace(submission, incarnation=self.incarnation)
            self.unacked[submission.seq] = (UNSENT, submission)
            self.submitted_fraction[submission.seq] = self.submitted_fraction.get(submission.seq, 0.0)
        self.seq += len(updates)

    def send_all_now(self) -> None:
        """End of mission: every unacknowledged submission goes on the next :meth:`resend`."""
        for seq in sorted(self.unacked):
            self.unacked[seq] = (UNSENT, self.unacked[seq][1])

    async def resend(self, tick: int) -> None:
        """Send what is due, in sequence order; stop at the first the aggregator did not take."""
        for seq in sorted(self.unacked):
            sent_tick, submission = self.unacked[seq]
            if sent_tick >= 0 and tick - sent_tick < self.resend_after_ticks:
                continue
            receipt = await self.client.ask("map_submit", keys.map_submit(self.rid), submission,
                                            expected=SubmissionReceipt, then=f"submission {seq} kept for resending",
                                            if_refused=f"submission {seq} dropped")
            if isinstance(receipt, Unanswered):
                if receipt.final:
                    # A typed refusal is final (the aggregator changed nothing and will not change its mind).
                    self.unacked.pop(seq, None)
                    self.refused[receipt.code or receipt.failure.value] += 1
                    continue
                return
            self.unacked[seq] = (tick, submission)
            self.take_receipt(receipt)

    def take_receipt(self, receipt: SubmissionReceipt) -> None:
        """Book a receipt (from a submission's reply or from a sync); one of an earlier run is not ours."""
        if receipt.status == "staged" or receipt.seq not in self.unacked or receipt.incarnation != self.incarnation:
            return
        _, submission = self.unacked.pop(receipt.seq)
        self.revenue += receipt.revenue
        if receipt.cells_accepted > 0:
            index = (int(submission.index[0]), int(submission.index[1]))
            self.sold_maps.append((index, self.submitted_fraction.get(receipt.seq, 0.0)))
        # Revenue goes to the behaviour that earned it, less what others are owed (4.2.5).
        allocation = {BehaviourName.LOCAL_AREA_EXPLORATION.value: receipt.revenue}
        self.handlers.emit("profit_allocated", allocation, tuple(submission.index))
        for name, amount in allocation.items():
            self.revenue_by_behaviour[name] = self.revenue_by_behaviour.get(name, 0.0) + amount
        if receipt.status == "refused" and submission.updated:
            log.info("%s: update %d refused (%s); offering it as new data", self.rid, receipt.seq, receipt.reason)
            self._resubmit_plain(submission)
        elif receipt.status == "refused":
            log.warning("%s: submission %d refused: %s", self.rid, receipt.seq, receipt.reason)

    def _resubmit_plain(self, submission: LocalMapSubmission) -> None:
        """An update the aggregator had nothing to replace with: offer it as new data instead."""
        plain = dataclasses.replace(submission, seq=self.seq, updated=False)
        self.unacked[self.seq] = (UNSENT, plain)
        self.seq += 1


__all__ = ["Failure", "MapTrader", "UNSENT"]
