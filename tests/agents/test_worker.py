"""Offloading calculate_profit (4.2.2): a worker's answer equals the robot's own.

The worker is the real actor on the in-process bus (the same codec both ways); over Zenoh
it is exercised by tests/agents/test_worker_pool.py and the missions with workers.
"""

from __future__ import annotations

import asyncio
import dataclasses

import numpy as np
import pytest

from agora.agents.runtime import keys
from agora.agents.runtime.bus import RemoteError
from agora.agents.worker import Worker
from agora.robot_core.behaviours.local_area_exploration import LocalAreaExploration
from agora.robot_core.cells import UNMAPPED, encode_cells
from agora.robot_core.geometry import Pose
from agora.robot_core.motion import default_robot_file
from agora.schemas.common import PoseData
from agora.schemas.compute import Economy, ProfitReply, ProfitRequest

pytestmark = pytest.mark.timeout(30)


def _request(seed: int) -> ProfitRequest:
    rng = np.random.default_rng(seed)
    grid = np.full((84, 84), UNMAPPED, dtype=np.uint8)
    yy, xx = np.mgrid[0:84, 0:84]
    grid[(xx - 42) ** 2 + (yy - 42) ** 2 <= rng.integers(15, 30) ** 2] = int(encode_cells(False, 3.0, error_scale=40))
    grid[rng.integers(0, 84, 40), rng.integers(0, 84, 40)] = int(encode_cells(True, 3.0, error_scale=40))
    pose = Pose((28 + 42) * 0.02, (28 + 42) * 0.02, float(rng.uniform(-3, 3)))
    return ProfitRequest(behaviour="LOCAL_AREA_EXPLORATION", rid="r1",
                         pose=PoseData(x_m=pose.x_m, y_m=pose.y_m, theta_rad=pose.theta_rad),
                         cov_xy_m2=np.diag([1e-5, 2e-5]), battery=0.8, local_index=(1, 1), local_cells=grid,
                         robot_toml=default_robot_file().read_text(), others_m=[(1.2, 1.5)],
                         economy=Economy(), geometry=(504, 84, 28, 14, 0.02))


@pytest.fixture
async def mesh(open_local_bus):
    worker = Worker(open_local_bus("worker"), "w1")
    task = asyncio.get_running_loop().create_task(worker.run())
    await asyncio.wait_for(worker.started.wait(), 10)
    try:
        yield open_local_bus("r1"), worker
    finally:
        worker.stop()
        await asyncio.wait_for(task, 10)


async def test_worker_answers_exactly_what_the_robot_computes(mesh):
    bus, worker = mesh
    utilities = []
    for seed in range(5):
        request = _request(seed)
        remote = await bus.ask(keys.compute_profit("w1", "r1"), request, expected=ProfitReply, timeout_s=5)
        local = LocalAreaExploration().calculate_profit(request)
        assert remote.worker == "w1" and local.worker == ""
        assert dataclasses.replace(remote, worker="") == local
        utilities.append(local.utility)
    assert sum(u > 0 for u in utilities) >= 3  # the cases are real choices, not empty answers
    assert worker.served == 5


async def test_unknown_behaviour_is_a_typed_error(mesh):
    bus, _ = mesh
    request = dataclasses.replace(_request(0), behaviour="TELEPORT")
    with pytest.raises(RemoteError) as info:
        await bus.ask(keys.compute_profit("w1", "r1"), request, expected=ProfitReply, timeout_s=5)
    assert info.value.error.code == "unknown_behaviour"


async def test_a_request_naming_another_robot_than_its_key_is_forged_and_each_robot_has_its_own_budget(mesh):
    # Issue 26, points 1 and 7: a profit request names its robot, so it travels on that robot's key.
    bus, worker = mesh
    with pytest.raises(RemoteError) as info:
        await bus.ask(keys.compute_profit("w1", "r2"), _request(0), expected=ProfitReply, timeout_s=5)
    assert (info.value.error.code, info.value.error.field) == ("forged", "rid")
    assert worker.served == 0
    await bus.ask(keys.compute_profit("w1", "r1"), _request(0), expected=ProfitReply, timeout_s=5)
    assert worker.served == 1
    # The forged ask was budgeted as r2 (whose key it used), the real one as r1: two clients, not one queue.
    assert worker.bus.gates[keys.compute_profit("w1", "*")].clients == 2
