"""The simulated driver's start: a robot that comes up before the world waits for it."""

import asyncio
import time

import numpy as np
import pytest

from agora.drivers.base import DriverError
from agora.drivers.sim_driver import SimDriver
from agora.robot_core.motion import default_robot_file, load_robot_file
from agora.sim.floors import Floor
from agora.sim.world import WorldActor, WorldState

MOTION = load_robot_file(default_robot_file())
FLOOR = Floor(name="open", occupied=np.pad(np.zeros((98, 98), bool), 1, constant_values=True))


async def test_a_robot_started_before_the_world_spawns_once_the_world_is_up(open_bus):
    driver = SimDriver(open_bus("r1"), "r1", timeout_s=10.0)
    spawning = asyncio.create_task(driver.start())
    world = WorldActor(open_bus("world"), WorldState.create(FLOOR, MOTION, ["r1"], seed=0), lockstep=False)
    running = asyncio.create_task(world.run())
    try:
        pose, env_cells, cell_m = await asyncio.wait_for(spawning, 10.0)
        assert env_cells == 100 and cell_m == FLOOR.cell_m
        assert pose == world.state.robots["r1"].pose
    finally:
        world.stop()
        await running


async def test_without_a_world_the_robot_gives_up_after_its_deadline(open_bus):
    driver = SimDriver(open_bus("r1"), "r1", timeout_s=0.3)
    started = time.monotonic()
    with pytest.raises(DriverError, match="did not spawn"):
        await driver.start()
    assert time.monotonic() - started >= 0.25  # it kept asking, not failing at the first silence
