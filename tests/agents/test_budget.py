"""Backpressure: a client over its budget is told ``busy`` at once; others are still served.

The gate's arithmetic is checked with an injected clock; the bus's use of it over a
real Zenoh router, with handlers held on an event the test controls (no sleeps).
"""

from __future__ import annotations

import asyncio
from collections.abc import Awaitable, Callable

import pytest

from agora.agents.runtime.budget import Budget, Gate, client_of
from agora.agents.runtime.bus import Bus, RemoteError
from agora.schemas.common import Ack

pytestmark = [pytest.mark.timeout(20)]

OpenBus = Callable[..., Bus]
WaitRouted = Callable[..., Awaitable[None]]
WAIT_S = 5.0


class FakeClock:
    def __init__(self) -> None:
        self.now_s = 100.0

    def __call__(self) -> float:
        return self.now_s


def test_the_client_id_comes_from_the_named_chunk_of_the_key():
    assert client_of("coalitions/r3/bid", 1) == "r3"
    assert client_of("map/sync/r7", 2) == "r7"
    assert client_of("map/area", None) is None
    assert client_of("map/submit", 2) == ""  # a key without the chunk: one anonymous client


def test_a_client_is_refused_past_its_in_flight_count_and_admitted_again_after_a_reply():
    gate = Gate(Budget(inflight_per_client=2, rate_per_s=1000.0, burst=1000.0))
    assert gate.admit("r1") is None and gate.admit("r1") is None
    reason = gate.admit("r1")
    assert reason is not None and "in flight" in reason
    assert gate.admit("r2") is None  # another client is not held up by r1
    gate.release("r1")
    assert gate.admit("r1") is None
    assert gate.busy == 1


def test_the_token_bucket_allows_a_burst_then_the_sustained_rate():
    clock = FakeClock()
    gate = Gate(Budget(inflight_per_client=1000, rate_per_s=10.0, burst=5.0), clock=clock)
    admitted = sum(gate.admit("r1") is None for _ in range(20))
    assert admitted == 5 and gate.busy == 15
    clock.now_s += 1.0  # one second: ten more tokens, but never more than the burst
    assert sum(gate.admit("r1") is None for _ in range(20)) == 5
    clock.now_s += 0.35
    assert sum(gate.admit("r1") is None for _ in range(20)) == 3
    assert gate.admit("r2") is None  # r2 has its own bucket


def test_the_total_in_flight_bounds_a_queryable_without_client_ids():
    gate = Gate(Budget(inflight_total=3))
    assert [gate.admit(None) is None for _ in range(5)] == [True, True, True, False, False]
    gate.release(None)
    assert gate.admit(None) is None


def test_clients_invented_by_a_flood_are_bounded_and_idle_ones_forgotten():
    clock = FakeClock()
    gate = Gate(Budget(max_clients=4, rate_per_s=1.0, burst=2.0), clock=clock)
    for name in ("a", "b", "c", "d"):
        assert gate.admit(name) is None
        gate.release(name)
    assert gate.admit("e") is not None  # nobody idle yet: the buckets are not full again
    assert gate.clients == 4
    clock.now_s += 5.0  # all refilled: indistinguishable from new clients, so forgotten
    assert gate.admit("e") is None
    assert gate.clients == 1


def test_a_budget_with_no_room_is_refused_at_construction():
    with pytest.raises(ValueError):
        Budget(inflight_per_client=0)
    with pytest.raises(ValueError):
        Budget(rate_per_s=0.0)


async def test_a_flooding_client_is_told_busy_at_once_while_another_client_is_served(
        open_bus: OpenBus, wait_routed: WaitRouted) -> None:
    server, flooder, honest = open_bus("server"), open_bus("flooder"), open_bus("honest")
    release = asyncio.Event()
    served: list[str] = []

    async def held(key: str, request: Ack) -> Ack:
        await release.wait()
        served.append(key)
        return Ack(detail=key)

    budget = Budget(inflight_per_client=3, rate_per_s=1000.0, burst=1000.0)
    server.queryable("svc/*/ask", held, expected=Ack, client_chunk=1, budget=budget)
    await wait_routed(flooder, "svc/r9/ask", "queryable")

    asks = [asyncio.ensure_future(flooder.ask("svc/r9/ask", Ack(), expected=Ack, timeout_s=WAIT_S * 2))
            for _ in range(8)]
    # Five of the eight are over r9's in-flight budget: they fail while the handler is still held.
    refused: list[asyncio.Future[Ack]] = []
    while len(refused) < 5:
        finished, _ = await asyncio.wait([a for a in asks if a not in refused], timeout=WAIT_S,
                                         return_when=asyncio.FIRST_COMPLETED)
        assert finished, "the asks over budget were not answered at once"
        refused.extend(finished)
    assert not release.is_set() and len(refused) == 5
    for ask in refused:
        with pytest.raises(RemoteError) as caught:
            ask.result()
        assert caught.value.error.code == "busy" and "in flight" in caught.value.error.message
    assert server.gates["svc/*/ask"].busy == 5 == server.busy_replies

    honest_ask = asyncio.ensure_future(honest.ask("svc/r1/ask", Ack(), expected=Ack, timeout_s=WAIT_S * 2))
    release.set()
    assert (await honest_ask).detail == "svc/r1/ask"  # r1 was admitted though r9 was full
    held_asks = [a for a in asks if a not in refused]
    assert [(await a).detail for a in held_asks] == ["svc/r9/ask"] * 3
    assert server.gates["svc/*/ask"].inflight == 0  # every slot given back
    assert len(served) == 4


async def test_a_client_over_its_rate_is_busy_and_the_queryable_keeps_serving(
        open_bus: OpenBus, wait_routed: WaitRouted) -> None:
    server, client = open_bus("server"), open_bus("client")

    async def echo(key: str, request: Ack) -> Ack:
        return Ack(detail=key)

    server.queryable("svc/*/ask", echo, expected=Ack, client_chunk=1,
                     budget=Budget(rate_per_s=1e-6, burst=3.0))
    await wait_routed(client, "svc/r2/ask", "queryable")
    outcomes = []
    for _ in range(5):
        try:
            outcomes.append((await client.ask("svc/r2/ask", Ack(), expected=Ack, timeout_s=WAIT_S)).detail)
        except RemoteError as exc:
            outcomes.append(exc.error.code)
    assert outcomes == ["svc/r2/ask"] * 3 + ["busy"] * 2
    assert (await client.ask("svc/r3/ask", Ack(), expected=Ack, timeout_s=WAIT_S)).detail == "svc/r3/ask"
