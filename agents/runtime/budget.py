"""Backpressure for queryables: what one client may have in flight, and how fast.

A service answers on the mesh, so any session can ask it anything at any rate.
Each queryable of a :class:`~agora.agents.runtime.bus.Bus` has one
:class:`Gate`; it admits a query or says why not, before the query is decoded
or queued, so a client over its budget gets ``ErrorReply(code="busy")`` at
once and costs the service almost nothing. Identity is where the query travels,
never what it says (KEYSPACE.md): for a key carrying a robot id (``{rid}``) the
gate keeps, per id, a count of queries in flight and a token bucket; every
queryable also bounds its total in flight (the only bound on shared reads such
as ``map/area``). The number of clients tracked is bounded too, so memory stays
bounded however many ids a flood invents. The defaults live here only
(:data:`DEFAULT_BUDGET`); a service passes its own :class:`Budget` where its
clients' natural rate differs.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field


@dataclass(frozen=True)
class Budget:
    """The limits of one queryable."""

    inflight_per_client: int = 8
    """Queries of one client queued or being served at once."""
    rate_per_s: float = 100.0
    """Sustained queries per second of one client (token-bucket refill)."""
    burst: float = 200.0
    """Queries one client may send at once after being idle (bucket size)."""
    inflight_total: int = 256
    """Queries of all clients queued or being served at once."""
    max_clients: int = 4096
    """Clients tracked at once; idle ones are forgotten first."""

    def __post_init__(self) -> None:
        if self.inflight_per_client < 1 or self.inflight_total < 1 or self.max_clients < 1:
            raise ValueError(f"budget limits must be at least 1: {self}")
        if not (self.rate_per_s > 0 and self.burst >= 1):
            raise ValueError(f"budget rate must be positive and burst at least 1: {self}")


DEFAULT_BUDGET = Budget()
"""What every queryable allows unless its service says otherwise: far above what an honest
robot asks (a handful of queries per tick, one at a time), far below a flood."""


@dataclass
class _Client:
    tokens: float
    stamp_s: float
    inflight: int = 0


@dataclass
class Gate:
    """Admission control of one queryable. Thread-safe: Zenoh's threads admit (so a query over
    budget is refused there, without waking the asyncio loop), the loop releases."""

    budget: Budget = DEFAULT_BUDGET
    clock: Callable[[], float] = time.monotonic
    inflight: int = 0
    busy: int = 0
    """Queries refused for being over budget."""
    _clients: dict[str, _Client] = field(default_factory=dict)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def admit(self, client: str | None) -> str | None:
        """Take a slot for a query of ``client`` (None: no identity); the reason if refused."""
        with self._lock:
            return self._admit(client)

    def _admit(self, client: str | None) -> str | None:
        b = self.budget
        if self.inflight >= b.inflight_total:
            return self._refuse(f"{self.inflight} queries in flight (at most {b.inflight_total})")
        if client is not None:
            state = self._client(client)
            if state is None:
                return self._refuse(f"{len(self._clients)} clients busy (at most {b.max_clients})")
            if state.inflight >= b.inflight_per_client:
                return self._refuse(f"{client!r} has {state.inflight} queries in flight "
                                    f"(at most {b.inflight_per_client})")
            if state.tokens < 1.0:
                return self._refuse(f"{client!r} is over {b.rate_per_s:g} queries/s (burst {b.burst:g})")
            state.tokens -= 1.0
            state.inflight += 1
        self.inflight += 1
        return None

    def release(self, client: str | None) -> None:
        """Give back the slot :meth:`admit` took (once per admitted query)."""
        with self._lock:
            self.inflight = max(0, self.inflight - 1)
            if client is not None and (state := self._clients.get(client)) is not None:
                state.inflight = max(0, state.inflight - 1)

    @property
    def clients(self) -> int:
        return len(self._clients)

    def _refuse(self, reason: str) -> str:
        self.busy += 1
        return reason

    def _client(self, client: str) -> _Client | None:
        now = self.clock()
        state = self._clients.get(client)
        if state is None:
            if len(self._clients) >= self.budget.max_clients and not self._forget_idle(now):
                return None
            state = self._clients[client] = _Client(tokens=self.budget.burst, stamp_s=now)
            return state
        elapsed = max(0.0, now - state.stamp_s)
        state.tokens = min(self.budget.burst, state.tokens + elapsed * self.budget.rate_per_s)
        state.stamp_s = now
        return state

    def _forget_idle(self, now: float) -> bool:
        """Drop the clients with nothing in flight and a full bucket (indistinguishable from
        new ones); True if that made room."""
        b = self.budget
        idle = [name for name, s in self._clients.items()
                if s.inflight == 0 and s.tokens + (now - s.stamp_s) * b.rate_per_s >= b.burst]
        for name in idle:
            del self._clients[name]
        return len(self._clients) < b.max_clients


def client_of(key_suffix: str, chunk: int | None) -> str | None:
    """The client id in chunk ``chunk`` of a key (relative to the mission), None without one."""
    if chunk is None:
        return None
    parts = key_suffix.split("/")
    return parts[chunk] if -len(parts) <= chunk < len(parts) else ""
