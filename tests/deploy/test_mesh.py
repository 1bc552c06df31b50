"""The actors as daemons in separate processes, meeting through a router on loopback.

Router, world, map aggregator, worker and one robot each run as a real
``agora`` subprocess (``agora router`` / ``agora agent KIND``), connected as
Zenoh clients to the router; the test joins the mesh with its own client Bus.
It sees the robot move and earn, the aggregator's map grow, and every process
stop cleanly on SIGINT; and, with the robot killed outright, the aggregator
marking it gone from liveliness alone (docs/architecture.md, the trust model).

Synchronisation is on lines the processes print, on liveliness tokens, on
robot state samples and on query replies, each with a deadline; never on sleep.
A daemon that dies while the test waits fails the wait at once, with every
daemon's stderr in the message.
"""

from __future__ import annotations

import asyncio
import os
import signal
import uuid
from collections.abc import AsyncIterator, Awaitable, Callable
from contextlib import asynccontextmanager
from typing import TypeVar

import numpy as np
import pytest

from agora.agents.runtime import keys
from agora.agents.runtime.bus import Bus
from agora.agents.runtime.zenoh_config import client_config
from agora.robot_core.cells import UNMAPPED
from agora.schemas.common import Ack
from agora.schemas.mapping import MapAreaRequest, MapPatch, MapSummary, TeamRequest, TeamState
from agora.schemas.robot import RobotState
from tests.deploy.procs import Daemon, Mesh, zenoh_thread

pytestmark = pytest.mark.slow

T = TypeVar("T")

ENV_CELLS = 504
TEST_S = 60.0
"""The whole of one test, start to clean stop."""
START_S = 20.0
"""Deadline for a daemon to print its 'running' line (imports and session on 2 busy cores)."""
EXIT_S = 5.0
"""A daemon that takes longer than this to exit on SIGINT hangs at exit: a bug."""


class MeshGuard:
    """The mesh under test, plus an event set when a daemon exits that the test did not stop."""

    def __init__(self, tag: str, *, mesh: Mesh | None = None) -> None:
        self.loop = asyncio.get_running_loop()
        self.mesh = mesh or Mesh(f"mesh-{tag}-{os.getpid()}-{uuid.uuid4().hex[:8]}", on_exit=self._exited)
        self.mesh.on_exit = self._exited
        self.expected_exits: set[str] = set()
        self.died = asyncio.Event()

    def _exited(self, daemon: Daemon) -> None:  # on a reader thread
        if daemon.name in self.expected_exits:
            return
        try:
            self.loop.call_soon_threadsafe(self.died.set)
        except RuntimeError:  # the test's loop is already closed
            pass

    async def within(self, work: Awaitable[T], *, timeout_s: float, what: str) -> T:
        """``work``'s result; fails with every daemon's stderr on timeout or if a daemon dies first."""
        task = asyncio.ensure_future(work)
        died = asyncio.ensure_future(self.died.wait())
        try:
            done, _ = await asyncio.wait({task, died}, timeout=timeout_s, return_when=asyncio.FIRST_COMPLETED)
        finally:
            died.cancel()
            if not task.done():
                task.cancel()
        if task in done:
            return task.result()
        why = "a daemon exited" if died in done else f"not within {timeout_s} s"
        pytest.fail(f"{what}: {why}\n{self.mesh.report()}")

    async def line(self, daemon: Daemon, needle: str) -> str:
        # The wait blocks on a condition variable: keep it off the event loop.
        return await asyncio.to_thread(daemon.wait_line, needle, timeout_s=START_S)

    async def stop(self, *names: str) -> None:
        """SIGINT each daemon in turn; each must exit with code 0 within EXIT_S."""
        for name in names:
            daemon = self.mesh.daemons[name]
            self.expected_exits.add(name)
            daemon.interrupt()
            code = await asyncio.to_thread(daemon.wait_exit, timeout_s=EXIT_S)
            assert code is not None, f"{name} still running {EXIT_S} s after SIGINT (hangs at exit)\n{daemon.report()}"
            assert code == 0, f"{name} exited with code {code} after SIGINT\n{daemon.report()}"

    async def kill(self, name: str) -> None:
        """SIGKILL: no on_stop, no undeclare; only the process's transport dies with it."""
        daemon = self.mesh.daemons[name]
        self.expected_exits.add(name)
        os.kill(daemon.pid, signal.SIGKILL)
        code = await asyncio.to_thread(daemon.wait_exit, timeout_s=EXIT_S)
        assert code == -signal.SIGKILL, daemon.report()

    def tracebacks(self) -> list[str]:
        return [d.report() for d in self.mesh.daemons.values() if any("Traceback" in line for line in d.lines())]

    def bus(self) -> Bus:
        return Bus.open(client_config(self.mesh.endpoint), mission=self.mesh.mission, name="test/mesh")


class LivelinessView:
    """The live ``alive/*/*`` tokens as the test's session sees them, with a change event."""

    def __init__(self, bus: Bus) -> None:
        self.alive: set[str] = set()
        self._changed = asyncio.Event()
        bus.watch_liveliness(keys.alive_all(), self._on_change)

    def _on_change(self, key: str, alive: bool) -> None:
        (self.alive.add if alive else self.alive.discard)(key)
        self._changed.set()

    async def until(self, predicate: Callable[[set[str]], bool]) -> None:
        while not predicate(self.alive):
            self._changed.clear()
            await self._changed.wait()


class StateWatch:
    """The latest ``robots/{rid}/state`` sample, with a change event."""

    def __init__(self, bus: Bus, rid: str) -> None:
        self.latest: RobotState | None = None
        self._changed = asyncio.Event()
        bus.subscribe(keys.robot_state(rid), self._on_state, expected=RobotState, sender="rid")

    def _on_state(self, _key: str, state: RobotState) -> None:
        self.latest = state
        self._changed.set()

    async def until(self, predicate: Callable[[RobotState], bool]) -> RobotState:
        while self.latest is None or not predicate(self.latest):
            self._changed.clear()
            await self._changed.wait()
        return self.latest


@asynccontextmanager
async def running_mesh(tag: str, *, aggregator_args: tuple[str, ...] = ()
                       ) -> AsyncIterator[tuple[MeshGuard, Bus, LivelinessView, StateWatch]]:
    """Router, then world, aggregator and worker together, then robot r1 once their tokens are up.

    The block stops what it started (see MeshGuard.stop); whatever is still running when it ends is killed.
    """
    guard = MeshGuard(tag)
    with guard.mesh as mesh:
        budget = asyncio.timeout(TEST_S)
        try:
            async with budget:
                router = mesh.start_router()
                assert "running" in await guard.line(router, "agora router ")
                async with guard.bus() as bus:
                    live = LivelinessView(bus)
                    states = StateWatch(bus, "r1")
                    world = mesh.start_agent("world", "--robots", "1")
                    aggregator = mesh.start_agent("map-aggregator", *aggregator_args)
                    worker = mesh.start_agent("worker", actor_id="w1")
                    await asyncio.gather(guard.line(world, "agora agent world world: running"),
                                         guard.line(aggregator, "agora agent map-aggregator map-aggregator: running"),
                                         guard.line(worker, "agora agent worker w1: running"))
                    # 'running' is printed before on_start; the token is declared after it, so
                    # the robot (which asks the world to spawn it at once) waits for the tokens.
                    need = {keys.alive("world", "world"), keys.alive("map-aggregator", "map-aggregator"),
                            keys.alive("worker", "w1")}
                    await guard.within(live.until(lambda alive: need <= alive), timeout_s=START_S,
                                       what=f"tokens {sorted(need)}")
                    robot = mesh.start_agent("robot", "--period", "0.02", actor_id="r1")
                    await guard.line(robot, "agora agent robot r1: running")
                    await guard.within(live.until(lambda alive: keys.alive("robot", "r1") in alive),
                                       timeout_s=START_S, what="the robot's token")
                    yield guard, bus, live, states
        except TimeoutError:
            if not budget.expired():
                raise
            pytest.fail(f"the test ran over {TEST_S} s\n{mesh.report()}")


async def _mapped_cells(bus: Bus) -> int:
    patch = await bus.ask(keys.MAP_AREA, MapAreaRequest(ix0=0, iy0=0, ix1=ENV_CELLS, iy1=ENV_CELLS),
                          expected=MapPatch, timeout_s=5.0)
    assert patch.cells.shape == (ENV_CELLS, ENV_CELLS)
    return int(np.count_nonzero(patch.cells != UNMAPPED))


async def _summary(bus: Bus) -> MapSummary:
    return await bus.ask(keys.MAP_SUMMARY, Ack(), expected=MapSummary, timeout_s=3.0)


@pytest.mark.timeout(TEST_S + 15)
async def test_router_world_aggregator_worker_and_robot_in_separate_processes_grow_the_map(
        asyncio_debug: None) -> None:
    async with running_mesh("grow") as (guard, bus, live, states):
        # The robot explores: it moves, and it is paid for the local maps it leaves behind.
        first = await guard.within(states.until(lambda s: s.moves > 0), timeout_s=15.0, what="a first move")
        paid = await guard.within(states.until(lambda s: s.revenue > 0 and s.moves > first.moves),
                                  timeout_s=20.0, what="more moves and revenue > 0")
        assert not paid.stopped, paid.stop_reason

        summary = await _summary(bus)
        assert summary.accepted > 0, summary
        assert summary.revenue.get("r1", 0.0) > 0.0, summary
        mapped_before = await _mapped_cells(bus)
        assert mapped_before > 0

        # The map grows: after a later payment, more cells are mapped than before.
        mapped_after = mapped_before
        while mapped_after <= mapped_before:
            revenue = states.latest.revenue
            await guard.within(states.until(lambda s, r=revenue: s.revenue > r), timeout_s=20.0,
                               what=f"revenue above {revenue:.1f} (map stuck at {mapped_after} cells)")
            mapped_after = await _mapped_cells(bus)
        later = await _summary(bus)
        assert later.accepted > summary.accepted
        assert later.revenue["r1"] > summary.revenue["r1"]

        # The worker is on the mesh, where the robot looks for it (alive/worker/*). Asked on a
        # session of its own: on a session that also watches liveliness (like `bus` here),
        # zenoh 1.10.2 now and then answers a liveliness get with no reply at all.
        async with guard.bus() as snapshot:
            workers = await snapshot.alive(keys.alive_all("worker"))
        assert workers == [keys.alive("worker", "w1")], f"alive: {workers}; watched: {sorted(live.alive)}"

        # Stopped, the robot hands in the local map it was still filling (no final tick running free).
        await guard.stop("r1")
        handed_in = await _summary(bus)
        assert handed_in.submissions > later.submissions, (later, handed_in)
        await guard.stop("w1", "map-aggregator", "world", "router")
    assert not guard.tracebacks(), "\n".join(guard.tracebacks())


@pytest.mark.timeout(TEST_S + 15)
async def test_a_killed_robot_is_marked_gone_by_the_aggregator(asyncio_debug: None) -> None:
    async with running_mesh("gone") as (guard, bus, live, states):
        await guard.within(states.until(lambda s: s.tick > 0), timeout_s=15.0, what="a first iteration")
        marked: asyncio.Future[TeamState] = asyncio.get_running_loop().create_future()

        def on_team(_key: str, team: TeamState) -> None:
            if "r1" in team.gone and not marked.done():
                marked.set_result(team)

        bus.subscribe(keys.TEAM_EVENTS, on_team, expected=TeamState)
        # This ask travels after the subscription on the same link: once it is answered, the
        # router routes the aggregator's team events to us.
        team = await bus.ask(keys.TEAM, TeamRequest(), expected=TeamState, timeout_s=3.0)
        assert "r1" in [s.rid for s in team.robots] and "r1" not in team.gone, team

        await guard.kill("r1")
        await guard.within(live.until(lambda alive: keys.alive("robot", "r1") not in alive), timeout_s=5.0,
                           what="the robot's token disappearing")

        team = await guard.within(marked, timeout_s=5.0, what="the aggregator marking r1 gone")
        assert team.gone == ["r1"]
        asked = await bus.ask(keys.TEAM, TeamRequest(), expected=TeamState, timeout_s=3.0)
        assert asked.gone == ["r1"]
        await guard.stop("w1", "map-aggregator", "world", "router")
    assert not guard.tracebacks(), "\n".join(guard.tracebacks())


@pytest.mark.timeout(START_S + EXIT_S + 15)
@pytest.mark.skipif(not os.path.isdir("/proc/self/task"), reason="needs Linux /proc to find Zenoh's threads")
def test_the_router_stops_on_a_sigint_the_kernel_hands_to_one_of_its_zenoh_threads() -> None:
    with Mesh(f"mesh-router-{os.getpid()}") as mesh:
        router = mesh.start_router()
        router.wait_line("agora router ", timeout_s=START_S)

        os.kill(zenoh_thread(router.pid), signal.SIGINT)

        assert router.wait_exit(timeout_s=EXIT_S) == 0, router.report()
