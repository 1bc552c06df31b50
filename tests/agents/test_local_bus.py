"""The in-process bus where it must match what Zenoh does beyond tests/agents/test_bus.py.

Key expressions are routed by Zenoh's own rules; a responder that goes away in the
middle of a query leaves its asker with NoResponder, not a hang; a queryable over
its budget answers busy at once; every message goes through the codec.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from dataclasses import dataclass

import pytest
import zenoh

from agora.agents.runtime.budget import Budget
from agora.agents.runtime.bus import NoResponder, RemoteError
from agora.agents.runtime.local_bus import LocalBus, intersects
from agora.agents.runtime.transport import Bus
from agora.schemas.common import Ack, ClockTick

pytestmark = pytest.mark.timeout(15)

OpenLocal = Callable[..., LocalBus]
WAIT_S = 5.0


@pytest.mark.parametrize(("a", "b", "meets"), [
    ("agora/m/robots/*/state", "agora/m/robots/r1/state", True),
    ("agora/m/robots/*/state", "agora/m/robots/r1/truth", False),
    ("agora/m/alive/**", "agora/m/alive/robot/r1", True),
    ("agora/m/**", "agora/m", True),
    ("agora/m/map/sync/*", "agora/m/map/sync", False),
    ("agora/m1/team", "agora/m2/team", False),
])
def test_keys_are_matched_by_zenohs_rules(a: str, b: str, meets: bool) -> None:
    assert intersects(a, b) is meets
    assert intersects(b, a) is meets


async def test_both_buses_have_every_member_of_the_protocol(open_local_bus: OpenLocal, open_bus) -> None:
    """Actors take the protocol; the type checker holds the signatures, this the names."""
    members = {name for name in vars(Bus) if not name.startswith("_")} | set(Bus.__annotations__)
    members |= {"__aenter__", "__aexit__"}
    for bus in (open_local_bus("local"), open_bus("zenoh")):
        assert {name for name in members if not hasattr(bus, name)} == set(), type(bus).__name__


async def test_an_invalid_key_is_refused_at_declaration_as_zenoh_refuses_it(open_local_bus: OpenLocal) -> None:
    bus = open_local_bus("b")
    with pytest.raises(zenoh.ZError):
        bus.subscribe("clock//tick", lambda key, msg: None)


async def test_a_message_the_codec_cannot_encode_is_refused_at_the_publisher(open_local_bus: OpenLocal) -> None:
    @dataclass
    class NotASchema:
        x: int = 1

    bus = open_local_bus("b")
    with pytest.raises(Exception):  # noqa: B017 - whatever the codec raises for an unknown type
        bus.publish("clock/tick", NotASchema())


async def test_a_responder_closing_mid_query_leaves_the_asker_with_no_responder(open_local_bus: OpenLocal) -> None:
    asker, server = open_local_bus("asker"), open_local_bus("server")
    entered = asyncio.Event()

    async def hang(key: str, request: Ack) -> Ack:
        entered.set()
        await asyncio.Event().wait()
        return Ack()

    server.queryable("svc", hang, expected=Ack)
    ask = asyncio.ensure_future(asker.ask("svc", Ack(), expected=Ack, timeout_s=600.0))
    await asyncio.wait_for(entered.wait(), WAIT_S)
    server.close()

    with pytest.raises(NoResponder):
        await asyncio.wait_for(ask, WAIT_S)


async def test_a_queryable_over_its_budget_answers_busy_at_once(open_local_bus: OpenLocal) -> None:
    asker, server = open_local_bus("asker"), open_local_bus("server")
    release = asyncio.Event()

    async def slow(key: str, request: Ack) -> Ack:
        await release.wait()
        return Ack(detail=key)

    server.queryable("coalitions/*/bid", slow, expected=Ack, client_chunk=1,
                     budget=Budget(inflight_per_client=1))
    first = asyncio.ensure_future(asker.ask("coalitions/r1/bid", Ack(), expected=Ack, timeout_s=WAIT_S))
    await asyncio.sleep(0)  # the first query is admitted before the second is sent
    with pytest.raises(RemoteError) as caught:
        await asker.ask("coalitions/r1/bid", Ack(), expected=Ack, timeout_s=600.0)
    other = asyncio.ensure_future(asker.ask("coalitions/r2/bid", Ack(), expected=Ack, timeout_s=WAIT_S))
    release.set()

    assert caught.value.error.code == "busy"
    assert (await first).detail == "coalitions/r1/bid"
    assert (await other).detail == "coalitions/r2/bid"  # another client was never held up
    assert server.busy_replies == 1


async def test_samples_are_delivered_later_on_the_loop_never_inside_publish(open_local_bus: OpenLocal) -> None:
    bus = open_local_bus("b")
    got: list[int] = []
    bus.subscribe("clock/tick", lambda key, msg: got.append(msg.tick), expected=ClockTick)

    bus.publish("clock/tick", ClockTick(tick=1))
    assert got == []  # as with Zenoh, the handler runs on a later turn of the loop
    await asyncio.sleep(0)
    await asyncio.sleep(0)

    assert got == [1]


async def test_a_bus_on_another_mission_hears_nothing(local_network, mission: str) -> None:
    ours, theirs = local_network.bus(mission=mission), local_network.bus(mission=mission + "x")
    got: list[int] = []
    theirs.subscribe("clock/tick", lambda key, msg: got.append(msg.tick), expected=ClockTick)
    ours.subscribe("clock/tick", lambda key, msg: got.append(-msg.tick), expected=ClockTick)

    ours.publish("clock/tick", ClockTick(tick=1))
    await asyncio.sleep(0)
    await asyncio.sleep(0)

    assert got == [-1]
