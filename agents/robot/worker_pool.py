"""The robot's compute workers (4.2.2): who is live, who is loaded, who stopped answering.

A robot evaluates the candidates of one decision with ``calculate_profit``; the
pool shares them out over the live workers, a few at a time to each, so two
workers share one robot's work. The function is pure: a worker's reply is
bit-identical to the local one, so who answers never changes a decision.

- A worker whose liveliness token goes is forgotten at once; the requests it
  still holds are asked again of another worker or computed locally, and it is
  never asked again until its token is back.
- A worker that does not answer in time is benched: not asked for a while that
  doubles while it keeps failing (a link that is down but whose lease has not
  yet run out), with one log line each time, not one per request.
- With no worker left the robot computes alone.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections import Counter, deque
from collections.abc import Awaitable, Callable
from typing import Protocol

from agora.agents.robot.services import Asker
from agora.agents.runtime import keys
from agora.agents.runtime.transport import BusError
from agora.schemas.compute import ProfitReply, ProfitRequest

log = logging.getLogger(__name__)
LocalEvaluation = Callable[[ProfitRequest], ProfitReply]


class WorkerBus(Asker, Protocol):
    """What the pool needs of a bus (the Zenoh bus or an in-process one): asks, and the workers' tokens."""

    def watch_liveliness(self, suffix: str, handler: Callable[[str, bool], Awaitable[None] | None], *,
                         in_place: bool = False) -> None: ...


class WorkerPool:
    """The workers one robot may ask, and what it asked of each."""

    def __init__(self, bus: WorkerBus, *, timeout_s: float, local: LocalEvaluation, window: int = 2,
                 bench_s: float = 2.0, bench_max_s: float = 60.0) -> None:
        self.bus = bus
        self.window = window
        """Requests one worker holds at a time for this robot."""
        self.timeout_s = timeout_s
        self.local = local
        self.bench_s = bench_s
        self.bench_max_s = bench_max_s
        self.live: set[str] = set()
        self.in_flight: Counter[str] = Counter()
        self.asked: Counter[str] = Counter()
        """Requests sent to each worker (so an operator sees the spread, and a test that a gone one is left)."""
        self.answered: Counter[str] = Counter()
        self.retried = 0
        """Requests asked again elsewhere because their worker went or failed."""
        self.computed_locally = 0
        self._benched_until: dict[str, float] = {}
        self._bench_next: dict[str, float] = {}
        self._gone: dict[str, asyncio.Event] = {}

    def watch(self) -> None:
        """Follow the workers' liveliness tokens (current ones included)."""
        self.bus.watch_liveliness(keys.alive_all("worker"), self._on_liveliness, in_place=True)

    @property
    def offloaded(self) -> int:
        return sum(self.answered.values())

    def _on_liveliness(self, key: str, alive: bool) -> None:
        wid = keys.last_chunk(key)
        if alive:
            self.live.add(wid)
            self._gone[wid] = asyncio.Event()
            self._benched_until.pop(wid, None)
            self._bench_next.pop(wid, None)
        else:
            self.live.discard(wid)
            gone = self._gone.pop(wid, None)
            if gone is not None:
                gone.set()  # wakes the asks it still holds: they go elsewhere now
            if self.in_flight[wid]:
                log.info("%s: worker %s is gone; asking its %d requests elsewhere", self.bus.name, wid,
                         self.in_flight[wid])

    def _usable(self) -> list[str]:
        now = time.monotonic()
        return sorted(w for w in self.live if self._benched_until.get(w, 0.0) <= now)

    async def evaluate(self, request: ProfitRequest) -> ProfitReply:
        """One reply: from a live worker if one answers, else computed here."""
        (reply,) = await self.evaluate_all([request])
        return reply

    async def evaluate_all(self, requests: list[ProfitRequest]) -> list[ProfitReply]:
        """Every request's reply, in the order asked.

        Each usable worker takes up to ``window`` requests at a time from one shared queue, so the
        deadline of an ask covers the worker's work, not a queue of this robot's own requests. A
        request whose worker fails or goes is put back for another worker; one that no usable worker
        is left to try is computed here.
        """
        replies: list[ProfitReply | None] = [None] * len(requests)
        waiting = deque(range(len(requests)))
        tried: list[set[str]] = [set() for _ in requests]

        def next_for(wid: str) -> int | None:
            for i in waiting:
                if wid not in tried[i]:
                    waiting.remove(i)
                    return i
            return None

        async def consume(wid: str) -> None:
            while wid in self._usable() and (i := next_for(wid)) is not None:
                tried[i].add(wid)
                reply = await self._ask(wid, requests[i])
                if reply is not None:
                    replies[i] = reply
                    continue
                self.retried += 1
                waiting.append(i)

        # One slot of each worker in turn, least loaded first: two requests go to two workers.
        by_load = sorted(self._usable(), key=lambda w: (self.in_flight[w], self.asked[w], w))
        consumers = [consume(w) for _ in range(self.window) for w in by_load]
        if consumers:
            await asyncio.gather(*consumers)
        for i, reply in enumerate(replies):
            if reply is None:
                self.computed_locally += 1
                replies[i] = self.local(requests[i])
        return [r for r in replies if r is not None]

    async def _ask(self, wid: str, request: ProfitRequest) -> ProfitReply | None:
        gone = self._gone.get(wid)
        if gone is None:
            return None
        self.in_flight[wid] += 1
        self.asked[wid] += 1
        ask = asyncio.ensure_future(self.bus.ask(keys.compute_profit(wid, request.rid), request, expected=ProfitReply,
                                                 timeout_s=self.timeout_s))
        token_went = asyncio.ensure_future(gone.wait())
        try:
            done, _ = await asyncio.wait({ask, token_went}, return_when=asyncio.FIRST_COMPLETED)
            if ask not in done:
                ask.cancel()
                await asyncio.gather(ask, return_exceptions=True)  # its end, whatever it was, is heard
                return None
            try:
                reply = ask.result()
            except BusError as exc:
                self._bench(wid, exc)
                return None
            self.answered[wid] += 1
            self._bench_next.pop(wid, None)
            return reply
        finally:
            self.in_flight[wid] -= 1
            token_went.cancel()

    def _bench(self, wid: str, exc: BusError) -> None:
        if self._benched_until.get(wid, 0.0) > time.monotonic():
            return  # another request to it failed meanwhile: benched already
        period = self._bench_next.get(wid, self.bench_s)
        self._benched_until[wid] = time.monotonic() + period
        self._bench_next[wid] = min(period * 2, self.bench_max_s)
        log.warning("%s: worker %s did not answer (%s); not asking it for %.0f s", self.bus.name, wid, exc, period)

    def figures(self) -> dict[str, float]:
        out = {"offloaded": float(self.offloaded), "computed_locally": float(self.computed_locally),
               "retried": float(self.retried), "workers_live": float(len(self.live))}
        out.update({f"asked/{wid}": float(n) for wid, n in sorted(self.asked.items())})
        return out
