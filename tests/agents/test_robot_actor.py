"""The robot actor's logic with a scripted driver on the in-process bus (2.2, 3.2.2): no router, no world.

A robot that cannot reach the aggregator keeps exploring alone and keeps what it has
not sold; when the aggregator comes back, the robot's next iteration resends it and is
paid. The test drives the robot as the conductor does (``clock/tick`` in,
``clock/done/{rid}`` out) and looks only at what travels on the bus: the aggregator's
summary and the robot's state reports. It relies on RobotActor(bus, driver, RobotConfig)
and run(), the Driver protocol, and the lockstep keys; nothing inside the robot.
"""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator, Callable

import numpy as np
import pytest

from agora.agents.aggregator.actor import MapAggregator
from agora.agents.aggregator.store import MapStore
from agora.agents.robot import RobotActor, RobotConfig
from agora.agents.runtime import keys
from agora.agents.runtime.local_bus import LocalBus
from agora.drivers.base import Readings
from agora.robot_core.geometry import Pose
from agora.robot_core.local_map import MapGeometry
from agora.robot_core.motion import Move, default_robot_file
from agora.schemas.common import Ack, ClockDone, ClockTick
from agora.schemas.compute import Economy
from agora.schemas.mapping import MapSummary
from agora.schemas.robot import CompassReading, FootprintScan, OdometryReading, RobotState

pytestmark = pytest.mark.timeout(60)
ENV_CELLS = 168
ECONOMY = Economy(emax=40.0)
WAIT_S = 20.0


class ScriptedDriver:
    """A robot standing at (1.0, 1.0) m in an empty room: every scan sees free floor ahead; moves are recorded."""

    def __init__(self, rid: str) -> None:
        self.rid = rid
        self.moves: list[tuple[int, Move]] = []
        ahead = np.linspace(0.22, 0.44, 12)
        across = np.linspace(-0.06, 0.06, 7)
        self.points = np.array([(x, y) for x in ahead for y in across], dtype=np.float32)

    async def start(self) -> tuple[Pose, int, float]:
        return Pose(1.0, 1.0, 0.0), ENV_CELLS, 0.02

    async def sense(self, tick: int) -> Readings:
        scan = FootprintScan(rid=self.rid, tick=tick, scan_id=tick, points_robot_m=self.points,
                             occupied=np.zeros(len(self.points), dtype=bool))
        return Readings(scan=scan, compass=CompassReading(rid=self.rid, tick=tick, theta_rad=0.0),
                        odometry=OdometryReading(rid=self.rid, tick=tick, kind="none", direction=0, burst_us=0))

    async def act(self, tick: int, move: Move) -> None:
        self.moves.append((tick, move))


class Conductor:
    """The test's side of the lockstep clock: publish a tick, wait for the robot's done."""

    def __init__(self, bus: LocalBus, rid: str) -> None:
        self.bus = bus
        self.rid = rid
        self.done: asyncio.Queue[int] = asyncio.Queue()
        self.states: list[RobotState] = []
        bus.subscribe(keys.clock_done(rid), lambda _k, msg: self.done.put_nowait(msg.tick), expected=ClockDone)
        bus.subscribe(keys.robot_state(rid), lambda _k, msg: self.states.append(msg), expected=RobotState)

    async def tick(self, tick: int, *, final: bool = False) -> None:
        self.bus.publish(keys.CLOCK_TICK, ClockTick(tick=tick, final=final))
        while await asyncio.wait_for(self.done.get(), WAIT_S) != tick:
            pass


@pytest.fixture
async def running(open_local_bus: Callable[..., LocalBus]) -> AsyncIterator[Callable]:
    """``await start(actor)`` runs an actor until the test ends."""
    actors: list[tuple[object, asyncio.Task[None]]] = []

    async def start(actor):
        task = asyncio.get_running_loop().create_task(actor.run())
        actors.append((actor, task))
        started = asyncio.get_running_loop().create_task(actor.started.wait())
        await asyncio.wait({started, task}, timeout=WAIT_S, return_when=asyncio.FIRST_COMPLETED)
        started.cancel()
        assert actor.started.is_set(), "the actor did not start"
        return actor

    yield start
    for actor, task in reversed(actors):
        actor.stop()
        await asyncio.wait_for(asyncio.gather(task, return_exceptions=True), WAIT_S)


async def test_a_robot_that_cannot_reach_the_aggregator_keeps_its_map_and_sells_it_when_it_is_back(
        open_local_bus: Callable[..., LocalBus], running) -> None:
    conductor = Conductor(open_local_bus("conductor"), "r1")
    driver = ScriptedDriver("r1")
    config = RobotConfig(rid="r1", robot_toml=default_robot_file().read_text(), economy=ECONOMY, use_workers=False,
                         incarnation=11)
    robot = await running(RobotActor(open_local_bus("robot/r1"), driver, config))

    # No aggregator on the mesh: the robot senses, plans and acts alone, then hands its map in, unheard.
    for tick in (1, 2, 3):
        await conductor.tick(tick)
    await conductor.tick(4, final=True)
    assert [t for t, _ in driver.moves] == [1, 2, 3]  # every iteration ended in a move
    assert conductor.states and conductor.states[-1].revenue == 0.0

    aggregator = MapAggregator(open_local_bus("map-aggregator"), MapStore(MapGeometry(env_cells=ENV_CELLS), ECONOMY),
                               lockstep=False)
    await running(aggregator)
    before = await conductor.bus.ask(keys.MAP_SUMMARY, Ack(), expected=MapSummary, timeout_s=WAIT_S)
    assert before.submissions == 0  # nothing reached it while it was away

    await conductor.tick(5)  # the next iteration resends what was kept

    after = await conductor.bus.ask(keys.MAP_SUMMARY, Ack(), expected=MapSummary, timeout_s=WAIT_S)
    assert after.accepted >= 1 and after.revenue.get("r1", 0.0) > 0
    assert conductor.states[-1].revenue == pytest.approx(after.revenue["r1"])  # the robot was paid what was sold
    assert robot.failure is None
