"""The Actor base: mailbox order, tell/ask, deadlines, stop, timers, hooks, clean-up.

The mailbox tests run on the in-process bus; the clean-up tests (the Zenoh session closed on
every exit path) on a real Zenoh bus to a router.

Tests wait on events and futures the actor resolves. Where a test needs a task
it just created to have taken its first step (and queued its work), it waits
one loop turn with :func:`_next_turn`, a FIFO hand-off, not a timed sleep.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import AsyncIterator, Awaitable, Callable
from typing import Any

import pytest

from agora.agents.runtime.actor import Actor, ActorStopped
from agora.agents.runtime.bus import Bus, RemoteError
from agora.schemas.common import Ack

pytestmark = [pytest.mark.timeout(15), pytest.mark.usefixtures("asyncio_debug")]

OpenBus = Callable[..., Bus]
WAIT_S = 5.0


class Probe(Actor):
    """An actor that records its hooks."""

    kind = "probe"

    def __init__(self, bus: Bus, actor_id: str = "p1", **kwargs: Any) -> None:
        super().__init__(bus, actor_id, **kwargs)
        self.hooks: list[str] = []

    async def on_start(self) -> None:
        self.hooks.append("start")

    async def on_stop(self) -> None:
        self.hooks.append("stop")


class Resilient(Probe):
    """Keeps going after a failed item, remembering what failed."""

    def __init__(self, bus: Bus, actor_id: str = "p1", **kwargs: Any) -> None:
        super().__init__(bus, actor_id, **kwargs)
        self.failures: list[BaseException] = []

    async def on_failure(self, exc: BaseException) -> None:
        self.failures.append(exc)


class FailsToStart(Probe):
    async def on_start(self) -> None:
        await super().on_start()
        raise RuntimeError("no driver")


Start = Callable[[Actor], Awaitable["asyncio.Task[None]"]]


@pytest.fixture
async def start() -> AsyncIterator[Start]:
    """``await start(actor)``: run it and wait until it has started; stopped and awaited at teardown."""
    tasks: list[tuple[Actor, asyncio.Task[None]]] = []

    async def starter(actor: Actor) -> asyncio.Task[None]:
        task = asyncio.get_running_loop().create_task(actor.run())
        tasks.append((actor, task))
        started = asyncio.get_running_loop().create_task(actor.started.wait())
        await asyncio.wait({started, task}, timeout=WAIT_S, return_when=asyncio.FIRST_COMPLETED)
        started.cancel()
        assert actor.started.is_set(), "the actor did not start"
        return task

    yield starter
    for actor, task in tasks:
        actor.stop()
        await asyncio.wait_for(asyncio.gather(task, return_exceptions=True), WAIT_S)


async def _next_turn() -> None:
    """Let every callback already scheduled on the loop run once (FIFO), then return."""
    turn = asyncio.get_running_loop().create_future()
    asyncio.get_running_loop().call_soon(turn.set_result, None)
    await turn


# ---------------------------------------------------------------- tell / ask


async def test_tell_runs_work_one_item_at_a_time_in_order(open_local_bus: OpenBus, start: Start) -> None:
    actor = Probe(open_local_bus())
    await start(actor)
    log: list[str] = []
    done = asyncio.Event()

    def item(i: int) -> Callable[[], Awaitable[None]]:
        async def work() -> None:
            log.append(f"begin {i}")
            await _next_turn()  # a yield point: concurrent items would interleave here
            log.append(f"end {i}")
        return work

    assert all(actor.tell(item(i)) for i in range(4))
    assert actor.tell(done.set)
    await asyncio.wait_for(done.wait(), WAIT_S)

    assert log == [f"{edge} {i}" for i in range(4) for edge in ("begin", "end")]


async def test_ask_returns_the_result_of_sync_and_async_work(open_local_bus: OpenBus, start: Start) -> None:
    actor = Probe(open_local_bus())
    await start(actor)

    async def later() -> str:
        await _next_turn()
        return "computed"

    assert await actor.ask(lambda: 40 + 2, timeout_s=WAIT_S) == 42
    assert await actor.ask(later, timeout_s=WAIT_S) == "computed"


async def test_ask_reraises_the_works_exception_at_the_caller_and_the_actor_carries_on(
        open_local_bus: OpenBus, start: Start) -> None:
    actor = Probe(open_local_bus())
    await start(actor)

    def broken() -> None:
        raise KeyError("r9")

    with pytest.raises(KeyError, match="r9"):
        await actor.ask(broken, timeout_s=WAIT_S)

    # The caller got the error; the actor did not fail because of it.
    assert actor.failure is None
    assert await actor.ask(lambda: "still here", timeout_s=WAIT_S) == "still here"


async def test_ask_with_a_deadline_on_slow_work_raises_timeout_error(open_local_bus: OpenBus, start: Start) -> None:
    actor = Probe(open_local_bus())
    await start(actor)
    release = asyncio.Event()

    async def slow() -> str:
        await release.wait()
        return "late"

    started = time.monotonic()
    with pytest.raises(TimeoutError):
        await actor.ask(slow, timeout_s=0.2)
    assert time.monotonic() - started < 0.2 + 1.0

    release.set()  # the slow item finishes; its late result goes nowhere
    assert await actor.ask(lambda: "next", timeout_s=WAIT_S) == "next"
    assert actor.failure is None


async def test_pending_asks_fail_with_actor_stopped_when_the_actor_stops(open_local_bus: OpenBus, start: Start) -> None:
    actor = Probe(open_local_bus())
    run = await start(actor)
    gate, busy = asyncio.Event(), asyncio.Event()

    async def blocking() -> str:
        busy.set()
        await gate.wait()
        return "finished"

    in_flight = asyncio.get_running_loop().create_task(actor.ask(blocking, timeout_s=WAIT_S))
    await asyncio.wait_for(busy.wait(), WAIT_S)
    queued = asyncio.get_running_loop().create_task(actor.ask(lambda: "never runs", timeout_s=WAIT_S))
    await _next_turn()
    assert actor.mailbox.qsize() == 1  # the second ask waits behind the first

    actor.stop()
    gate.set()

    with pytest.raises(ActorStopped):
        await asyncio.wait_for(queued, WAIT_S)
    assert await asyncio.wait_for(in_flight, WAIT_S) == "finished"  # work in hand is finished
    await asyncio.wait_for(run, WAIT_S)
    with pytest.raises(ActorStopped):  # and a stopped actor refuses new asks at once
        await actor.ask(lambda: None, timeout_s=WAIT_S)
    assert actor.tell(lambda: None) is False


async def test_a_full_mailbox_makes_tell_return_false_and_counts_dropped(open_local_bus: OpenBus, start: Start) -> None:
    actor = Probe(open_local_bus(), mailbox_size=2)
    await start(actor)
    gate, busy, done = asyncio.Event(), asyncio.Event(), asyncio.Event()
    ran: list[str] = []

    async def blocking() -> None:
        busy.set()
        await gate.wait()

    assert actor.tell(blocking)
    await asyncio.wait_for(busy.wait(), WAIT_S)  # taken out of the mailbox: two free slots

    assert actor.tell(lambda: ran.append("a"))
    assert actor.tell(lambda: (ran.append("b"), done.set()))
    assert actor.tell(lambda: ran.append("c")) is False
    assert actor.dropped == 1

    gate.set()
    await asyncio.wait_for(done.wait(), WAIT_S)
    assert ran == ["a", "b"]


async def test_a_query_to_an_actor_with_a_full_mailbox_is_refused_as_busy(
        open_local_bus: OpenBus, start: Start) -> None:
    class Server(Probe):
        async def on_start(self) -> None:
            await super().on_start()

            async def serve(key: str, request: Ack) -> Ack:
                return Ack(detail="served")

            self.bus.queryable("svc", serve, expected=Ack)

    server = Server(open_local_bus("server"), mailbox_size=1)
    asker = open_local_bus("asker")
    await start(server)
    assert await asker.ask("svc", Ack(), expected=Ack, timeout_s=WAIT_S) == Ack(detail="served")

    gate, busy = asyncio.Event(), asyncio.Event()

    async def blocking() -> None:
        busy.set()
        await gate.wait()

    server.tell(blocking)
    await asyncio.wait_for(busy.wait(), WAIT_S)
    assert server.tell(lambda: None)  # the one slot is now taken
    try:
        with pytest.raises(RemoteError) as caught:
            await asker.ask("svc", Ack(), expected=Ack, timeout_s=WAIT_S)
    finally:
        gate.set()
    assert caught.value.error.code == "busy"
    assert server.dropped == 1


# ---------------------------------------------------------------- timers and stop


async def test_sleep_returns_false_early_when_the_actor_stops(open_local_bus: OpenBus, start: Start) -> None:
    actor = Probe(open_local_bus())
    await start(actor)
    assert await actor.sleep(0.01) is True  # a sleep that runs its course says so

    nap = asyncio.get_running_loop().create_task(actor.sleep(30.0))
    await _next_turn()
    started = time.monotonic()
    actor.stop()

    assert await asyncio.wait_for(nap, WAIT_S) is False
    assert time.monotonic() - started < 1.0
    assert await actor.sleep(30.0) is False  # and a stopping actor does not sleep at all


async def test_every_queues_work_periodically_and_stops_with_the_actor(open_local_bus: OpenBus, start: Start) -> None:
    actor = Probe(open_local_bus())
    run = await start(actor)
    ticks: list[int] = []
    three = asyncio.Event()

    def tick() -> None:
        ticks.append(len(ticks))
        if len(ticks) == 3:
            three.set()

    actor.every(0.01, tick)
    await asyncio.wait_for(three.wait(), WAIT_S)
    actor.stop()
    await asyncio.wait_for(run, WAIT_S)

    timers = actor._timers  # private, but whether the timer tasks ended is the point
    assert timers and all(timer.done() for timer in timers)
    assert actor.tell(tick) is False  # nothing can queue more work after the stop


async def test_on_start_and_on_stop_run_once_each(open_local_bus: OpenBus, start: Start) -> None:
    actor = Probe(open_local_bus())
    run = await start(actor)
    assert actor.hooks == ["start"]

    actor.stop()
    actor.stop()
    await asyncio.wait_for(run, WAIT_S)
    await asyncio.wait_for(actor.wait_stopped(), WAIT_S)

    assert actor.hooks == ["start", "stop"]


async def test_a_failing_told_item_is_logged_counted_and_skipped_and_the_actor_goes_on(
        open_local_bus: OpenBus, start: Start) -> None:
    actor = Probe(open_local_bus())
    await start(actor)
    boom = RuntimeError("motor stalled")

    def fail() -> None:
        raise boom

    actor.tell(fail)
    actor.tell(fail)
    assert await actor.ask(lambda: "alive", timeout_s=WAIT_S) == "alive"  # the items after it still run

    assert actor.failure is None and actor.last_failure is boom
    assert actor.bus.errors == {"RuntimeError": 2}
    assert not actor.stopping and not actor.bus.closed


async def test_an_overridden_on_failure_can_keep_the_actor_running(open_local_bus: OpenBus, start: Start) -> None:
    actor = Resilient(open_local_bus())
    await start(actor)

    def fail() -> None:
        raise RuntimeError("one bad frame")

    actor.tell(fail)
    assert await actor.ask(lambda: "alive", timeout_s=WAIT_S) == "alive"
    assert [str(exc) for exc in actor.failures] == ["one bad frame"]
    assert not actor.stopping


# ---------------------------------------------------------------- the bus is closed on every path


async def test_the_bus_is_closed_after_a_normal_stop(open_bus: OpenBus, start: Start) -> None:
    actor = Probe(open_bus())
    run = await start(actor)
    assert not actor.bus.closed

    actor.stop()
    await asyncio.wait_for(run, WAIT_S)

    assert actor.bus.closed
    assert actor.bus.session.is_closed()


async def test_the_bus_is_closed_when_on_start_raises(open_bus: OpenBus) -> None:
    actor = FailsToStart(open_bus())

    with pytest.raises(RuntimeError, match="no driver"):
        await asyncio.wait_for(actor.run(), WAIT_S)

    assert not actor.started.is_set()
    assert actor.bus.closed
    assert actor.bus.session.is_closed()


async def test_the_bus_is_closed_when_run_is_cancelled(open_bus: OpenBus, start: Start) -> None:
    actor = Probe(open_bus())
    run = await start(actor)

    run.cancel()
    with pytest.raises(asyncio.CancelledError):
        await asyncio.wait_for(run, WAIT_S)

    assert actor.bus.closed
    assert actor.hooks == ["start", "stop"]
