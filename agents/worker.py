"""A compute worker (4.2.2): evaluates behaviours' calculate_profit for robots.

It serves ``compute/{wid}/profit/{rid}``: a ProfitRequest in, the ProfitReply the
behaviour computes, out. The function is pure, so the answer is bit-identical
to the one the robot would compute itself; only ``worker`` tells who did it.
"""

from __future__ import annotations

import dataclasses
import time

from agora.agents.runtime import keys
from agora.agents.runtime.actor import Actor
from agora.agents.runtime.budget import Budget
from agora.agents.runtime.transport import Bus
from agora.robot_core.behaviours import default_registry
from agora.robot_core.behaviours.base import BehaviourRegistry
from agora.schemas.common import ErrorReply
from agora.schemas.compute import ProfitReply, ProfitRequest


PROFIT_BUDGET = Budget(inflight_per_client=8, rate_per_s=400.0, burst=400.0, inflight_total=64)
"""A profit request costs milliseconds, so the queue is kept short: past 64 waiting, or past a
robot's own 8 in flight or 400 a second (a robot keeps two in flight per worker), the robot is
told busy at once and evaluates locally (4.2.2): the answer is the same either way."""


class Worker(Actor):
    kind = "worker"

    def __init__(self, bus: Bus, wid: str, *, registry: BehaviourRegistry | None = None) -> None:
        super().__init__(bus, wid)
        self.registry = registry or default_registry()
        self.served = 0
        self.busy_s = 0.0

    async def on_start(self) -> None:
        # The asking robot's id is in the key: a request naming another robot is refused as forged, and each
        # robot has its own budget (issue 26, points 1 and 7).
        self.bus.queryable(keys.compute_profit(self.id, "*"), self._profit, expected=ProfitRequest, sender="rid",
                           client_chunk=3, budget=PROFIT_BUDGET)

    def figures(self) -> dict[str, float]:
        return {"served": float(self.served), "busy_s": self.busy_s}

    async def _profit(self, _key: str, request: ProfitRequest) -> ProfitReply | ErrorReply:
        try:
            behaviour = self.registry.create(request.behaviour)
        except ValueError as exc:
            return ErrorReply(code="unknown_behaviour", message=str(exc), field="behaviour")
        started = time.perf_counter()
        reply = behaviour.calculate_profit(request)
        self.busy_s += time.perf_counter() - started
        self.served += 1
        return dataclasses.replace(reply, worker=self.id)
