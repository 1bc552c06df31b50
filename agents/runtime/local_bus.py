"""An in-process bus: actors meet without a Zenoh router, for unit tests of their logic.

A :class:`LocalNetwork` stands where the router would be; every :class:`LocalBus`
opened from it reaches the others. Everything an actor sees is what the Zenoh bus
gives it (:mod:`bus_core` is shared): each message is encoded and decoded through
the codec, so a payload that would not survive the wire does not survive here;
keys are routed by Zenoh's own key-expression rules (``zenoh.KeyExpr.intersects``,
wildcards included); a query nobody serves raises :class:`NoResponder`, one
nobody answers in time :class:`AskTimeout`, a refusal :class:`RemoteError`; each
queryable has its admission gate (``busy`` at once when over budget); a closed
bus's liveliness tokens go, and every watcher hears it. Delivery is never
synchronous: samples, queries and liveliness changes are scheduled on the loop,
as Zenoh's threads hand them over.

What it does not model: the network itself (latency, loss, a router between
sites, access control, the liveliness lease of a frozen process). Those stay with
the integration tests that run Zenoh for real.
"""

from __future__ import annotations

import asyncio
import functools
from dataclasses import dataclass, field
from typing import Any

import zenoh

from agora.agents.runtime.budget import DEFAULT_BUDGET, Budget, Gate, client_of
from agora.agents.runtime.bus_core import BusCore, RawReply, Serving, Subscription
from agora.agents.runtime.identity import SenderField
from agora.agents.runtime.transport import LivelinessHandler, QueryHandler, SampleHandler
from agora.schemas import encode


@functools.lru_cache(maxsize=8192)
def intersects(a: str, b: str) -> bool:
    """Whether key expressions ``a`` and ``b`` share a key, by Zenoh's rules (raises on an invalid one)."""
    return bool(zenoh.KeyExpr(a).intersects(zenoh.KeyExpr(b)))


@dataclass(frozen=True)
class _Queryable:
    key: str
    bus: LocalBus
    serving: Serving
    client_chunk: int | None


@dataclass(frozen=True)
class _Watcher:
    key: str
    bus: LocalBus
    handler: LivelinessHandler
    in_place: bool


@dataclass
class _Replies:
    """What one ask collects: it ends when every responder has dropped its query."""

    done: asyncio.Future[None]
    waiting: int
    replies: list[RawReply] = field(default_factory=list)

    def responder_done(self) -> None:
        self.waiting -= 1
        if self.waiting <= 0 and not self.done.done():
            self.done.set_result(None)


class _LocalQuery:
    """One responder's view of one ask (:class:`~agora.agents.runtime.bus_core.PendingQuery`)."""

    def __init__(self, replies: _Replies, responder: LocalBus) -> None:
        self._replies = replies
        self._responder = responder
        self._dropped = False

    def reply_ok(self, data: bytes) -> None:
        if not self._dropped and not self._replies.done.done():
            self._replies.replies.append((True, data))

    def reply_err(self, data: bytes) -> None:
        if not self._dropped and not self._replies.done.done():
            self._replies.replies.append((False, data))

    def drop(self) -> None:
        if self._dropped:
            return
        self._dropped = True
        self._responder.pending.discard(self)
        self._replies.responder_done()


class LocalNetwork:
    """Where in-process buses meet: their subscribers, queryables and liveliness tokens."""

    def __init__(self) -> None:
        self.subscribers: list[tuple[str, LocalBus, Subscription]] = []
        self.queryables: list[_Queryable] = []
        self.tokens: list[tuple[str, LocalBus]] = []
        self.watchers: list[_Watcher] = []
        self.buses: list[LocalBus] = []

    def bus(self, *, mission: str, name: str = "") -> LocalBus:
        """Open a bus on this network (the caller closes it, or :meth:`close` closes them all)."""
        bus = LocalBus(self, mission=mission, loop=asyncio.get_running_loop(), name=name)
        self.buses.append(bus)
        return bus

    def close(self) -> None:
        for bus in self.buses:
            bus.close()

    def _tell_watchers(self, key: str, alive: bool) -> None:
        for w in self.watchers:
            if intersects(w.key, key):
                w.bus.loop.call_soon(w.bus._deliver_liveliness, w.handler, w.in_place, key, alive)

    def _forget(self, bus: LocalBus) -> None:
        self.subscribers = [s for s in self.subscribers if s[1] is not bus]
        self.queryables = [q for q in self.queryables if q.bus is not bus]
        self.watchers = [w for w in self.watchers if w.bus is not bus]
        gone = [key for key, owner in self.tokens if owner is bus]
        self.tokens = [t for t in self.tokens if t[1] is not bus]
        for key in gone:
            self._tell_watchers(key, False)


class LocalBus(BusCore):
    """One actor's bus on a :class:`LocalNetwork` (see the module docstring)."""

    def __init__(self, network: LocalNetwork, *, mission: str, loop: asyncio.AbstractEventLoop,
                 name: str = "") -> None:
        super().__init__(mission=mission, loop=loop, name=name)
        self.network = network
        self.pending: set[_LocalQuery] = set()
        """Queries this bus is answering; dropped (their askers told) when it closes."""

    async def __aenter__(self) -> LocalBus:
        return self

    def close(self) -> None:
        """Leave the network: declarations go, tokens go (watchers hear it), queries in hand are dropped."""
        if self._closed:
            return
        self._closed = True
        self.network._forget(self)
        for query in list(self.pending):
            query.drop()

    # ------------------------------------------------------------ pub/sub

    def publish(self, suffix: str, msg: Any) -> None:
        if self._closed:
            return
        key = self.key(suffix)
        data = encode(msg)
        self.messages_out += 1
        for expr, bus, sub in self.network.subscribers:
            if intersects(expr, key):
                bus.loop.call_soon(bus._deliver_sample, sub, key, data)

    def subscribe(self, suffix: str, handler: SampleHandler, *, expected: type | None = None,
                  sender: SenderField | None = None) -> None:
        key = self.key(suffix)
        intersects(key, key)  # an invalid key expression raises here, as Zenoh's declaration does
        self.network.subscribers.append((key, self, Subscription(handler, expected, sender)))

    # ------------------------------------------------------------ queries

    def queryable(self, suffix: str, handler: QueryHandler, *, expected: type | None = None,
                  sender: SenderField | None = None, client_chunk: int | None = None,
                  budget: Budget = DEFAULT_BUDGET, in_place: bool = False) -> None:
        gate = self.gates[suffix] = Gate(budget)
        key = self.key(suffix)
        intersects(key, key)
        self.network.queryables.append(_Queryable(key, self, Serving(handler, expected, sender, gate, in_place),
                                                  client_chunk))

    async def _query_raw(self, suffix: str, payload: bytes | None, *,
                         timeout_s: float) -> tuple[list[RawReply], bool]:
        key = self.key(suffix)
        targets = [q for q in self.network.queryables if intersects(q.key, key)]
        if not targets:
            return [], False
        replies = _Replies(self.loop.create_future(), waiting=len(targets))
        for target in targets:
            responder = target.bus
            query = _LocalQuery(replies, responder)
            responder.pending.add(query)
            client = client_of(responder.suffix(key), target.client_chunk)
            if (reason := target.serving.gate.admit(client)) is not None:
                responder._refuse_busy(query, reason)  # at once, as Zenoh's thread refuses it
                continue
            responder.loop.call_soon(responder._on_query, target.serving, query, key, payload, client)
        try:
            await asyncio.wait_for(asyncio.shield(replies.done), timeout_s)
        except TimeoutError:
            replies.done.cancel()  # a late reply is left out
            return list(replies.replies), True
        return replies.replies, False

    # ------------------------------------------------------------ liveliness

    def declare_token(self, suffix: str) -> None:
        key = self.key(suffix)
        intersects(key, key)
        self.network.tokens.append((key, self))
        self.network._tell_watchers(key, True)

    def watch_liveliness(self, suffix: str, handler: LivelinessHandler, *, in_place: bool = False) -> None:
        key = self.key(suffix)
        watcher = _Watcher(key, self, handler, in_place)
        self.network.watchers.append(watcher)
        for token, _owner in self.network.tokens:  # history: the tokens already there
            if intersects(key, token):
                self.loop.call_soon(self._deliver_liveliness, handler, in_place, token, True)

    async def alive(self, suffix: str, *, timeout_s: float = 1.0) -> list[str]:
        key = self.key(suffix)
        return sorted({self.suffix(token) for token, _owner in self.network.tokens if intersects(key, token)})
