"""A free-running robot stops at emax as a lockstep one does (issue 27.5), over a real Zenoh router.

A robot daemon running free used to go on "ticking" after it stopped: its tick and its state reports
went on for ever (tick 15,374 with an error above emax), so it looked as if it had run on. Now the
stop check ends every iteration in both modes; a free-running robot that stops hands in its map at
once and iterates no more: its last state report is the stopped one.
"""

from __future__ import annotations

import asyncio
from typing import Any

import numpy as np
import pytest

from agora.agents.aggregator.actor import MapAggregator
from agora.agents.aggregator.store import MapStore
from agora.agents.robot import RobotActor, RobotConfig
from agora.agents.runtime import keys
from agora.drivers.sim_driver import SimDriver
from agora.robot_core.behaviours import default_registry
from agora.robot_core.behaviours.base import Behaviour, Check, Outcome, RobotContext, StackEntry
from agora.robot_core.local_map import MapGeometry
from agora.robot_core.motion import Move, default_robot_file, parse_robot_file
from agora.schemas.compute import Economy, ProfitReply, ProfitRequest
from agora.schemas.robot import RobotState
from agora.sim.floors import floor_from_spec
from agora.sim.world import WorldActor, WorldState

pytestmark = [pytest.mark.slow, pytest.mark.timeout(300)]
EMAX = 4.0
STEPS_AFTER_STOP = 5
WAIT_S = 240.0


class Drive(Behaviour):
    """Always worth a little, and never done: drive and turn, whatever the error (what made the daemon's
    robot move on above emax was a behaviour already adopted, which does not look at the error)."""

    name = "DRIVE"
    profit_centric = True
    handles_contact = True

    def calculate_profit(self, request: ProfitRequest) -> ProfitReply:
        return ProfitReply(behaviour=self.name, utility=1.0)

    def check_state(self, ctx: RobotContext, entry: StackEntry) -> Check:
        return Check(Outcome.CONTINUE)

    def next_move(self, ctx: RobotContext, entry: StackEntry) -> Move | None:
        return Move.rotate(1) if ctx.contact or ctx.tick % 3 == 0 else Move.forward(ctx.motion.max_burst_us)


class CountingDriver(SimDriver):
    senses = 0

    async def sense(self, tick: int) -> Any:
        self.senses += 1
        return await super().sense(tick)


class WatchedRobot(RobotActor):
    """The real robot; the test learns when the timer has come round a few times since it stopped."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.steps_since_stop = 0
        self.watched = asyncio.Event()

    async def step(self, tick: int) -> None:
        if self.stopped_reason:
            self.steps_since_stop += 1
            if self.steps_since_stop >= STEPS_AFTER_STOP:
                self.watched.set()
        await super().step(tick)


async def test_a_free_running_robot_stops_at_emax_hands_in_and_iterates_no_more(open_bus):
    floor = floor_from_spec("office", np.random.default_rng(3))
    robot_toml = default_robot_file().read_text(encoding="utf-8")
    economy = Economy(emax=EMAX)
    world_state = WorldState.create(floor, parse_robot_file(robot_toml), ["r1"], seed=3)
    geometry = MapGeometry(env_cells=floor.size_cells, cell_m=floor.cell_m)
    aggregator = MapAggregator(open_bus("map-aggregator"), MapStore(geometry, economy), lockstep=False)
    world = WorldActor(open_bus("world"), world_state, lockstep=False)
    states: list[RobotState] = []
    stopped_heard = asyncio.Event()

    def on_state(_key: str, state: RobotState) -> None:
        states.append(state)
        if state.stopped:
            stopped_heard.set()

    watcher = open_bus("watcher")
    watcher.subscribe(keys.robot_state("r1"), on_state, expected=RobotState)
    registry = default_registry(discover=False)
    registry.register(Drive)
    bus = open_bus("r1")
    driver = CountingDriver(bus, "r1")
    robot = WatchedRobot(bus, driver, RobotConfig(rid="r1", robot_toml=robot_toml, economy=economy, lockstep=False,
                                                  period_s=0.01, behaviours=("DRIVE",), use_workers=False,
                                                  idle_limit=0, incarnation=1), registry=registry)
    tasks = [asyncio.get_running_loop().create_task(actor.run()) for actor in (aggregator, world)]
    try:
        for actor in (aggregator, world):
            await asyncio.wait_for(actor.started.wait(), 30)
        tasks.append(asyncio.get_running_loop().create_task(robot.run()))
        await asyncio.wait_for(robot.watched.wait(), WAIT_S)
        # What the robot did and said, after its timer came round STEPS_AFTER_STOP times since it stopped.
        senses, moves, tick = driver.senses, robot.moves, robot.tick
        assert robot.stopped_reason.startswith("localisation error above emax"), robot.stopped_reason
        await robot.ask(lambda: None, timeout_s=30)  # one more turn of its mailbox
        assert (driver.senses, robot.moves, robot.tick) == (senses, moves, tick)
        assert world_state.robots["r1"].moves == moves  # the world saw no move after the stop either
        # Its state reports: the first above emax is the stopped one, and the last one there is.
        await asyncio.wait_for(stopped_heard.wait(), 30)
        stopped = [s for s in states if s.stopped]
        assert states[-1].stopped and states[-1].tick == tick and all(s.tick == tick for s in stopped)
        going = [s for s in states if not s.stopped]
        assert going and max(s.error_cells2 for s in going) <= EMAX < states[-1].error_cells2
        # It handed its map in when it stopped, not only at shutdown.
        assert robot.trader.unacked == {} and robot.sold_maps
        assert any(rid == "r1" for rid, _, _ in aggregator.store.receipts)
    finally:
        robot.stop()
        world.stop()
        aggregator.stop()
        await asyncio.wait_for(asyncio.gather(*tasks, return_exceptions=True), 60)

