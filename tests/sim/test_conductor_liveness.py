"""The conductor never drops a live robot, drops a dead one at once, and survives late services.

Real Zenoh on loopback. Two robots are stand-ins on buses in this process (their
``done`` can be held back on an event the test controls: a robot that is alive but
late); a third is a process of its own (tests/sim/clock_robot.py) that the test
kills with SIGKILL. The committer is a queryable the test holds the same way.
Everything waits on events and on lines the conductor logs, never on sleeps.
"""

from __future__ import annotations

import asyncio
import logging
import signal
import subprocess
import sys
import threading
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from agora.agents.runtime import keys
from agora.agents.runtime.bus import Bus
from agora.schemas.common import Ack, ClockDone, ClockTick, CommitRequest
from agora.sim import conductor as conductor_module
from agora.sim.conductor import Conductor, MissionStalled

pytestmark = [pytest.mark.slow, pytest.mark.timeout(90)]

ROBOT_SCRIPT = Path(__file__).with_name("clock_robot.py")
WAIT_S = 30.0


class LogWatch(logging.Handler):
    """Sets an asyncio event when a record matching ``predicate`` is logged."""

    def __init__(self) -> None:
        super().__init__(level=logging.WARNING)
        self.records: list[logging.LogRecord] = []
        self._waiters: list[tuple[Callable[[logging.LogRecord], bool], asyncio.Event]] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.records.append(record)
        for predicate, event in self._waiters:
            if predicate(record):
                event.set()

    async def wait_for(self, predicate: Callable[[logging.LogRecord], bool]) -> logging.LogRecord:
        event = asyncio.Event()
        self._waiters.append((predicate, event))
        if not any(predicate(r) for r in self.records):
            await asyncio.wait_for(event.wait(), WAIT_S)
        return next(r for r in reversed(self.records) if predicate(r))


class StandIn:
    """A robot stand-in on its own bus: token, tick subscription, ``done`` unless held."""

    def __init__(self, bus: Bus, rid: str) -> None:
        self.bus, self.rid = bus, rid
        self.release = asyncio.Event()
        self.release.set()
        self.ticks: list[int] = []
        self.done: set[int] = set()
        self.holding = asyncio.Event()
        """Set while it waits on ``release`` with a new tick."""
        bus.subscribe(keys.CLOCK_TICK, self._on_tick, expected=ClockTick)
        bus.declare_token(keys.alive("robot", rid))

    async def _on_tick(self, _key: str, tick: ClockTick) -> None:
        if tick.tick not in self.ticks:
            self.ticks.append(tick.tick)
            if not self.release.is_set():
                self.holding.set()
            await self.release.wait()
            self.holding.clear()
            self.done.add(tick.tick)
        if tick.tick in self.done:  # a repeated tick: the done again, as a robot does
            self.bus.publish(keys.clock_done(self.rid), ClockDone(actor=self.rid, tick=tick.tick))


class Committer:
    """``clock/commit/world``: records each tick committed, can be held back."""

    def __init__(self, bus: Bus) -> None:
        self.committed: list[int] = []
        self.release = asyncio.Event()
        self.release.set()
        self._changed = asyncio.Event()
        bus.queryable(keys.clock_commit("world"), self._commit, expected=CommitRequest)
        bus.declare_token(keys.alive("world", "world"))

    async def _commit(self, _key: str, request: CommitRequest) -> Ack:
        await self.release.wait()
        if request.tick not in self.committed:
            self.committed.append(request.tick)
        self._changed.set()
        return Ack()

    async def until(self, tick: int) -> None:
        while not self.committed or self.committed[-1] < tick:
            self._changed.clear()
            await asyncio.wait_for(self._changed.wait(), WAIT_S)


def start_robot_process(endpoint: str, mission: str, rid: str) -> subprocess.Popen[str]:
    proc = subprocess.Popen([sys.executable, str(ROBOT_SCRIPT), endpoint, mission, rid], text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL)
    ready = threading.Event()

    def read() -> None:
        for line in proc.stdout:  # type: ignore[union-attr]
            if line.strip() == "ready":
                ready.set()

    threading.Thread(target=read, daemon=True).start()
    if not ready.wait(WAIT_S):
        proc.kill()
        raise AssertionError(f"robot process {rid} never got ready: {proc.stderr.read() if proc.stderr else ''}")
    return proc


@pytest.fixture
def log_watch() -> Iterator[LogWatch]:
    handler = LogWatch()
    logger = logging.getLogger(conductor_module.__name__)
    logger.addHandler(handler)
    yield handler
    logger.removeHandler(handler)


async def test_a_late_live_robot_is_waited_for_and_a_killed_one_is_dropped_at_once(
        zenoh_router: str, mission: str, open_bus: Callable[..., Bus], log_watch: LogWatch,
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(conductor_module, "WARN_EVERY_S", 1.0)
    committer = Committer(open_bus("world"))
    r1, r2 = StandIn(open_bus("r1"), "r1"), StandIn(open_bus("r2"), "r2")
    r3 = start_robot_process(zenoh_router, mission, "r3")
    conductor = Conductor(open_bus("conductor"), robots=["r1", "r2", "r3"], steps=10_000, committers=["world"],
                          error_scale=40.0, env_cells=100, metrics_every=0, ask_timeout_s=1.0)
    task = asyncio.get_running_loop().create_task(conductor.run())
    try:
        await committer.until(2)

        # r2 is alive but holds its done: the conductor waits (and says so), well past the
        # 5 s after which it used to drop a robot for good.
        r2.release.clear()
        held_at = len(r2.ticks) + 1
        record = await log_watch.wait_for(lambda r: "waiting" in r.getMessage() and "r2" in r.getMessage()
                                          and float(r.args[1]) >= 6.0)
        assert record.args[0] >= held_at  # the tick r2 holds
        assert "r2" not in conductor.gone
        assert committer.committed[-1] < record.args[0]  # that tick was not committed without it
        r2.release.set()
        await committer.until(record.args[0] + 2)
        assert "r2" not in conductor.gone

        # r3's process is killed: its token goes at once, and the ticks go on without it.
        ticks_before = len(r1.ticks)
        r3.send_signal(signal.SIGKILL)
        r3.wait(WAIT_S)
        await committer.until(committer.committed[-1] + 3)
        assert conductor.gone == {"r3"}
        assert len(r1.ticks) >= ticks_before + 3
        # Dropped by its token, not by a deadline: no "waiting for r3" warning was needed.
        assert not any("r3" in r.getMessage() and "waiting" in r.getMessage() for r in log_watch.records)
    finally:
        if r3.poll() is None:
            r3.kill()
        conductor.stop()
        await asyncio.wait_for(task, WAIT_S)


async def test_a_slow_committer_is_asked_again_and_a_gone_one_ends_the_mission_in_one_line(
        zenoh_router: str, mission: str, open_bus: Callable[..., Bus], log_watch: LogWatch) -> None:
    world_bus = open_bus("world")
    committer = Committer(world_bus)
    StandIn(open_bus("r1"), "r1")
    conductor = Conductor(open_bus("conductor"), robots=["r1"], steps=10_000, committers=["world"],
                          error_scale=40.0, env_cells=100, metrics_every=0, ask_timeout_s=0.5)
    task = asyncio.get_running_loop().create_task(conductor.run())
    try:
        await committer.until(1)
        committer.release.clear()  # the world is alive but slower than the ask's deadline
        record = await log_watch.wait_for(lambda r: "asking again" in r.getMessage())
        assert "world is alive" in record.getMessage()
        committer.release.set()
        last = committer.committed[-1]
        await committer.until(last + 2)
        assert committer.committed == sorted(set(committer.committed))  # each tick committed once

        world_bus.close()  # the world's token goes with its session
        with pytest.raises(MissionStalled) as stalled:
            await asyncio.wait_for(asyncio.shield(conductor.outcome), WAIT_S)
        message = str(stalled.value)
        assert "\n" not in message and "world is gone" in message and "clock/commit/world" in message
    finally:
        conductor.stop()
        await asyncio.wait_for(task, WAIT_S)


async def step(robot: StandIn) -> None:
    """Let a holding stand-in hand in the done of the tick it holds, and hold the next one."""
    await asyncio.wait_for(robot.holding.wait(), WAIT_S)
    robot.holding.clear()
    robot.release.set()
    robot.release.clear()  # the waiter woken by set() goes on; the next tick waits


async def test_a_done_for_a_tick_not_yet_published_or_going_backwards_is_dropped_and_changes_nothing(
        zenoh_router: str, mission: str, open_bus: Callable[..., Bus], log_watch: LogWatch,
        monkeypatch: pytest.MonkeyPatch, wait_routed) -> None:
    # Issue 26, point 3: a ``done`` no robot could send (a tick the conductor has not published, or a tick
    # below the robot's latest in the same run) must not let a tick be committed without the robot.
    monkeypatch.setattr(conductor_module, "WARN_EVERY_S", 1.0)
    committer = Committer(open_bus("world"))
    r1 = StandIn(open_bus("r1"), "r1")
    r1.release.clear()  # r1 holds its done of tick 1
    intruder = open_bus("intruder")
    conductor = Conductor(open_bus("conductor"), robots=["r1"], steps=10_000, committers=["world"],
                          error_scale=40.0, env_cells=100, metrics_every=0, ask_timeout_s=1.0)
    task = asyncio.get_running_loop().create_task(conductor.run())
    try:
        await wait_routed(intruder, keys.clock_done("r1"), "subscriber")
        for tick in range(2, 7):  # "r1 is done" with ticks to come, on r1's own key
            intruder.publish(keys.clock_done("r1"), ClockDone(actor="r1", tick=tick))
        dropped = await log_watch.wait_for(lambda r: "dropped clock/done/r1" in r.getMessage()
                                           and "tick 6" in r.getMessage())
        assert "field tick" in dropped.getMessage()
        await step(r1)  # tick 1 goes through; r1 holds tick 2
        await asyncio.wait_for(r1.holding.wait(), WAIT_S)
        record = await log_watch.wait_for(lambda r: "waiting" in r.getMessage() and r.args[0] == 2)
        assert "r1" in record.getMessage()
        assert committer.committed == [1]  # tick 2 waits for r1 itself, not for the forged dones
        await step(r1)
        await committer.until(2)
        intruder.publish(keys.clock_done("r1"), ClockDone(actor="r1", tick=1))  # r1 said 2 already
        await log_watch.wait_for(lambda r: "dropped clock/done/r1" in r.getMessage()
                                 and "after tick 2" in r.getMessage())
        assert conductor.refusals == {"ahead": 5, "backwards": 1}
        assert committer.committed == [1, 2] and conductor.done.keys() <= {3}
    finally:
        r1.release.set()
        conductor.stop()
        await asyncio.wait_for(task, WAIT_S)
