"""The Map Aggregator's wide-area grid over real Zenoh: its terrain cells close where a submitted wall runs."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest

from agora.agents.aggregator.actor import MapAggregator
from agora.agents.aggregator.store import MapStore
from agora.agents.runtime import keys
from agora.robot_core.cells import UNMAPPED
from agora.robot_core.planning.terrain import TERRAIN_CELLS
from agora.robot_core.rle import compress
from agora.schemas.common import PoseData
from agora.schemas.mapping import LocalMapSubmission, ScanRecord, SubmissionReceipt, WideAreaGrid, WideAreaRequest
from tests.agents.test_map_store import ECONOMY, GEOMETRY
from tests.robot_core.common import FREE, OCC

pytestmark = pytest.mark.timeout(30)
T = TERRAIN_CELLS


async def test_the_grid_carries_terrain_cells_that_a_wall_closes_and_free_ground_opens(local_network):
    robot = local_network.bus(mission="w")
    actor = MapAggregator(local_network.bus(mission="w"), MapStore(GEOMETRY, ECONOMY),
                          lockstep=False)
    task = asyncio.get_running_loop().create_task(actor.run())
    try:
        await asyncio.wait_for(actor.started.wait(), 10)
        plain = await robot.ask(keys.MAP_WIDE_AREA, WideAreaRequest(rid="r1"), expected=WideAreaGrid, timeout_s=5)
        assert plain.terrain is None, "only for a robot that routes over terrain"
        empty = await robot.ask(keys.MAP_WIDE_AREA, WideAreaRequest(rid="r1", terrain=True), expected=WideAreaGrid,
                                timeout_s=5)
        assert empty.terrain is not None and empty.terrain.shape == (GEOMETRY.env_cells // T,) * 2
        assert not empty.terrain.any(), "nothing is known yet"
        assert empty.unseen is not None and empty.unseen.all(), "nothing is seen yet"
        cells = np.full((84, 84), UNMAPPED, dtype=np.uint8)
        cells[:, :6 * T] = FREE
        cells[:, 3 * T + 2:3 * T + 4] = OCC  # a wall down terrain column 3 of the map
        # The robot drove up and down the strip: scans from eight places see all of it (a camera sees 0.46 m).
        scans = [ScanRecord(scan_id=k, pose=PoseData(x_m=x_m, y_m=y_m, theta_rad=0.0), error_cells2=0.0)
                 for k, (x_m, y_m) in enumerate((x, y) for x in (0.2, 0.6) for y in (0.2, 0.6, 1.0, 1.4))]
        receipt = await robot.ask(keys.map_submit("r1"), LocalMapSubmission(
            rid="r1", seq=0, index=(0, 0), cells_rle=compress(cells), scans=scans),
            expected=SubmissionReceipt, timeout_s=5)
        assert receipt.status == "accepted"
        grid = await robot.ask(keys.MAP_WIDE_AREA, WideAreaRequest(rid="r1", terrain=True), expected=WideAreaGrid,
                               timeout_s=5)
        terrain = grid.terrain
        assert terrain[:12, :3].all() and terrain[:12, 4:6].all(), "the free ground either side"
        assert not terrain[:, 3].any(), "the wall"
        assert not terrain[:, 6:].any() and not terrain[12:].any(), "unmapped ground"
        assert grid.unseen[:12, 6:].all() and not grid.unseen[:12, :6].any(), "the map's unmapped part is unseen"
        actor.stop()
        await asyncio.wait_for(task, 10)
    finally:
        robot.close()
