"""Both buses, one contract: pub/sub, queries, typed errors, liveliness.

Each test that needs no raw Zenoh session runs twice: on the Zenoh bus over a real
router on loopback, and on the in-process LocalBus, so the bus that actors' unit
tests use behaves as the one they deploy on. Every test synchronises on events and
futures resolved by the bus's handlers (and on Zenoh matching listeners, through
``wait_routed``), never on sleeps.
"""

from __future__ import annotations

import asyncio
import threading
import time
from collections.abc import Awaitable, Callable
from typing import Any

import pytest
import zenoh

from agora.agents.runtime.bus import AskTimeout, Bus, NoResponder, RemoteError
from agora.agents.runtime.zenoh_config import client_config
from agora.schemas import decode, encode
from agora.schemas.common import Ack, ClockTick, ErrorReply

pytestmark = [pytest.mark.timeout(15), pytest.mark.usefixtures("asyncio_debug")]

OpenBus = Callable[..., Bus]
WaitRouted = Callable[..., Awaitable[None]]
WAIT_S = 5.0


@pytest.fixture(params=["zenoh", "local"])
def transport(request: pytest.FixtureRequest) -> str:
    return str(request.param)


@pytest.fixture
def any_bus(transport: str, request: pytest.FixtureRequest) -> OpenBus:
    """``any_bus(name)``: a Zenoh bus to a real router, or a LocalBus on an in-process network."""
    return request.getfixturevalue("open_bus" if transport == "zenoh" else "open_local_bus")


@pytest.fixture
def routed(transport: str, request: pytest.FixtureRequest) -> WaitRouted:
    """``wait_routed`` for Zenoh; nothing to wait for in process (a declaration is there at once)."""
    if transport == "zenoh":
        return request.getfixturevalue("wait_routed")

    async def declared(*_args: object, **_kwargs: object) -> None:
        return None

    return declared


# ---------------------------------------------------------------- pub/sub


async def test_publish_delivers_decoded_message_on_the_loop_thread(any_bus: OpenBus,
                                                                    routed: WaitRouted) -> None:
    publisher, subscriber = any_bus("pub"), any_bus("sub")
    received: asyncio.Future[tuple[str, Any, int]] = asyncio.get_running_loop().create_future()
    subscriber.subscribe("clock/*", lambda key, msg: received.set_result((key, msg, threading.get_ident())),
                         expected=ClockTick)
    await routed(publisher, "clock/tick", "subscriber")

    publisher.publish("clock/tick", ClockTick(tick=3, final=True))

    key, msg, thread_id = await asyncio.wait_for(received, WAIT_S)
    assert key == "clock/tick"  # the concrete key, relative to the mission prefix
    assert msg == ClockTick(tick=3, final=True)
    assert thread_id == threading.get_ident()  # the loop's thread, not one of Zenoh's
    assert subscriber.bad_payloads == 0


async def test_malformed_sample_is_dropped_counted_and_the_subscription_keeps_working(
        open_bus: OpenBus, wait_routed: WaitRouted, zenoh_router: str) -> None:
    subscriber, publisher = open_bus("sub"), open_bus("pub")
    ticks: list[int] = []
    got: dict[int, asyncio.Event] = {1: asyncio.Event(), 2: asyncio.Event()}

    def on_tick(key: str, msg: ClockTick) -> None:
        ticks.append(msg.tick)
        got[msg.tick].set()

    subscriber.subscribe("clock/tick", on_tick, expected=ClockTick)
    with zenoh.open(client_config(zenoh_router)) as raw:
        key = subscriber.key("clock/tick")
        await wait_routed(raw, key, "subscriber")
        raw_publisher = raw.declare_publisher(key)
        # One session, one link: the samples arrive in the order they were put.
        raw_publisher.put(b"\xc1 this is not msgpack")
        raw_publisher.put(encode(Ack(detail="the wrong type for this key")))
        raw_publisher.put(encode(ClockTick(tick=1)))
        await asyncio.wait_for(got[1].wait(), WAIT_S)
        raw_publisher.undeclare()

    assert subscriber.bad_payloads == 2
    await wait_routed(publisher, "clock/tick", "subscriber")
    publisher.publish("clock/tick", ClockTick(tick=2))
    await asyncio.wait_for(got[2].wait(), WAIT_S)
    assert ticks == [1, 2]
    assert subscriber.bad_payloads == 2


# ---------------------------------------------------------------- queries


async def test_ask_returns_the_handlers_reply(any_bus: OpenBus, routed: WaitRouted) -> None:
    asker, server = any_bus("asker"), any_bus("server")
    threads: list[int] = []

    async def handler(key: str, request: ClockTick) -> Ack:
        threads.append(threading.get_ident())
        return Ack(detail=f"{key}: tick {request.tick}")

    server.queryable("echo", handler, expected=ClockTick)
    await routed(asker, "echo", "queryable")

    reply = await asker.ask("echo", ClockTick(tick=7), expected=Ack, timeout_s=WAIT_S)

    assert reply == Ack(detail="echo: tick 7")
    assert threads == [threading.get_ident()]


async def _refuse(key: str, request: Ack) -> ErrorReply:
    return ErrorReply(code="out_of_bounds", message="outside the floor", field="x_m")


async def _raise_value_error(key: str, request: Ack) -> Ack:
    raise ValueError("tick is in the future")


@pytest.mark.parametrize(("handler", "code", "field"), [
    (_refuse, "out_of_bounds", "x_m"),
    (_raise_value_error, "invalid", ""),
], ids=["returns-ErrorReply", "raises-ValueError"])
async def test_a_refusing_handler_gives_remote_error_with_its_code(
        any_bus: OpenBus, routed: WaitRouted, handler: Callable[..., Awaitable[Any]],
        code: str, field: str) -> None:
    asker, server = any_bus("asker"), any_bus("server")
    server.queryable("svc", handler, expected=Ack)
    await routed(asker, "svc", "queryable")

    with pytest.raises(RemoteError) as caught:
        await asker.ask("svc", Ack(), expected=Ack, timeout_s=WAIT_S)

    assert caught.value.error.code == code
    assert caught.value.error.field == field
    assert caught.value.error.message  # a person can read why
    assert server.bad_payloads == 0


async def test_a_malformed_request_is_refused_as_malformed_without_calling_the_handler(
        open_bus: OpenBus, wait_routed: WaitRouted, zenoh_router: str) -> None:
    asker, server = open_bus("asker"), open_bus("server")
    calls: list[Any] = []

    async def handler(key: str, request: Ack) -> Ack:
        calls.append(request)
        return Ack()

    server.queryable("svc", handler, expected=Ack)
    await wait_routed(asker, "svc", "queryable")

    # A well-formed message of the wrong type, through the bus ...
    with pytest.raises(RemoteError) as caught:
        await asker.ask("svc", ClockTick(tick=1), expected=Ack, timeout_s=WAIT_S)
    assert caught.value.error.code == "malformed"
    assert caught.value.error.field == "t"

    # ... and garbage bytes, through a plain Zenoh session. Its blocking get runs
    # in a thread: the server answers on this loop, which must stay free.
    with zenoh.open(client_config(zenoh_router)) as raw:
        replies = await asyncio.to_thread(
            lambda: list(raw.get(server.key("svc"), payload=b"\x00\xffgarbage", timeout=WAIT_S)))
    assert len(replies) == 1 and replies[0].err is not None
    refusal = decode(replies[0].err.payload.to_bytes(), ErrorReply)
    assert refusal.code == "malformed"
    assert refusal.field == "payload"

    assert calls == []
    assert server.bad_payloads == 2


async def test_a_reply_of_the_wrong_type_is_a_remote_error(any_bus: OpenBus, routed: WaitRouted) -> None:
    asker, server = any_bus("asker"), any_bus("server")

    async def handler(key: str, request: Ack) -> ClockTick:
        return ClockTick(tick=1)

    server.queryable("svc", handler)
    await routed(asker, "svc", "queryable")

    with pytest.raises(RemoteError) as caught:
        await asker.ask("svc", Ack(), expected=Ack, timeout_s=WAIT_S)
    assert caught.value.error.code == "unexpected"


async def test_ask_to_a_key_nobody_serves_raises_no_responder_quickly(any_bus: OpenBus) -> None:
    asker = any_bus("asker")

    # The router answers "no queryable" at once: had the asker waited out the deadline, it
    # would get AskTimeout (and this test would outlive its own pytest timeout first).
    with pytest.raises(NoResponder):
        await asker.ask("nobody/home", Ack(), expected=Ack, timeout_s=600.0)


async def test_ask_to_a_handler_that_never_answers_raises_ask_timeout_after_the_deadline(
        any_bus: OpenBus, routed: WaitRouted) -> None:
    asker, server = any_bus("asker"), any_bus("server")
    release, finished = asyncio.Event(), asyncio.Event()

    async def stuck(key: str, request: Ack) -> Ack:
        try:
            await release.wait()
            return Ack(detail="too late")
        finally:
            finished.set()

    server.queryable("stuck", stuck, expected=Ack)
    await routed(asker, "stuck", "queryable")
    deadline_s = 0.5
    started = time.monotonic()
    try:
        with pytest.raises(AskTimeout):
            await asker.ask("stuck", Ack(), expected=Ack, timeout_s=deadline_s)
        elapsed_s = time.monotonic() - started
    finally:
        release.set()
        await asyncio.wait_for(finished.wait(), WAIT_S)

    assert elapsed_s >= deadline_s - 0.05  # not before the deadline (a busy machine only makes it later)
    # Zenoh's own "Timeout" marker is not a responder's payload and not a bad one.
    assert asker.bad_payloads == 0


async def test_ask_all_gathers_the_replies_of_every_queryable(any_bus: OpenBus, routed: WaitRouted) -> None:
    asker = any_bus("asker")
    for name in ("w1", "w2"):
        bus = any_bus(name)

        async def answer(key: str, request: Ack, name: str = name) -> Ack:
            return Ack(detail=f"{name} answers {request.detail}")

        bus.queryable(f"compute/{name}/profit", answer, expected=Ack)
        await routed(asker, f"compute/{name}/profit", "queryable")
    refuser = any_bus("w3")
    refuser.queryable("compute/w3/profit", _refuse, expected=Ack)
    await routed(asker, "compute/w3/profit", "queryable")

    replies = await asker.ask_all("compute/*/profit", Ack(detail="q1"), expected=Ack, timeout_s=WAIT_S)

    answers = sorted(r.detail for r in replies if isinstance(r, Ack))
    refusals = [r for r in replies if isinstance(r, ErrorReply)]
    assert answers == ["w1 answers q1", "w2 answers q1"]
    assert [r.code for r in refusals] == ["out_of_bounds"]


# ---------------------------------------------------------------- liveliness


def _recorder(events: list[tuple[str, bool]], changed: asyncio.Event) -> Callable[[str, bool], None]:
    def on_change(key: str, alive: bool) -> None:
        events.append((key, alive))
        changed.set()

    return on_change


async def _wait_for(events: list[tuple[str, bool]], changed: asyncio.Event, expected: tuple[str, bool]) -> None:
    async def until() -> None:
        while expected not in events:
            changed.clear()
            await changed.wait()

    await asyncio.wait_for(until(), WAIT_S)


async def test_alive_lists_a_declared_token_once(any_bus: OpenBus) -> None:
    holder, watcher, looker = any_bus("holder"), any_bus("watcher"), any_bus("looker")
    events: list[tuple[str, bool]] = []
    changed = asyncio.Event()
    holder.declare_token("alive/robot/r1")
    # Seeing the token through a subscriber means the router holds it. The
    # looking is done from another bus: in zenoh 1.10.2 a session whose
    # liveliness subscriber has history=True intermittently gets no reply to
    # its own liveliness get for the tokens that subscriber matches.
    watcher.watch_liveliness("alive/**", _recorder(events, changed))
    await _wait_for(events, changed, ("alive/robot/r1", True))

    assert await looker.alive("alive/*/*") == ["alive/robot/r1"]
    assert await looker.alive("alive/robot/*") == ["alive/robot/r1"]
    assert await looker.alive("alive/worker/*") == []
    # The holder hears of its own token locally and through the router: listed once.
    assert await holder.alive("alive/robot/*") == ["alive/robot/r1"]


async def test_watch_liveliness_reports_true_then_false_when_the_other_bus_closes(any_bus: OpenBus) -> None:
    holder, early, late = any_bus("holder"), any_bus("early"), any_bus("late")
    early_events: list[tuple[str, bool]] = []
    late_events: list[tuple[str, bool]] = []
    early_changed, late_changed = asyncio.Event(), asyncio.Event()
    early.watch_liveliness("alive/robot/*", _recorder(early_events, early_changed))
    holder.declare_token("alive/robot/r1")
    await _wait_for(early_events, early_changed, ("alive/robot/r1", True))
    # A watcher that starts after the token exists still hears of it (history).
    late.watch_liveliness("alive/robot/*", _recorder(late_events, late_changed))
    await _wait_for(late_events, late_changed, ("alive/robot/r1", True))

    holder.close()

    await _wait_for(early_events, early_changed, ("alive/robot/r1", False))
    await _wait_for(late_events, late_changed, ("alive/robot/r1", False))
    assert early_events == [("alive/robot/r1", True), ("alive/robot/r1", False)]
    assert late_events == [("alive/robot/r1", True), ("alive/robot/r1", False)]
    assert await any_bus("looker").alive("alive/robot/*") == []


# ---------------------------------------------------------------- lifecycle


async def test_closing_a_bus_twice_is_harmless(any_bus: OpenBus) -> None:
    bus = any_bus("twice")
    bus.queryable("svc", _refuse)
    bus.declare_token("alive/robot/r1")
    bus.publish("clock/tick", ClockTick(tick=0))

    bus.close()
    bus.close()

    assert bus.closed
    assert not isinstance(bus, Bus) or bus.session.is_closed()
    bus.publish("clock/tick", ClockTick(tick=1))  # a no-op on a closed bus, not a crash
    with pytest.raises(NoResponder):
        await bus.ask("svc", Ack(), expected=Ack, timeout_s=0.5)
