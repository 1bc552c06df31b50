"""`agora map save`: a running aggregator's map, asked over a real Zenoh router, saved as
map_server files that read back as the aggregator's own cells (issue 30, point 2)."""

from __future__ import annotations

import asyncio
from pathlib import Path

import numpy as np
import pytest

from agora.agents.aggregator.actor import MapAggregator
from agora.agents.aggregator.store import MapStore
from agora.agents.runtime import keys
from agora.deploy.cli import build_parser, main
from agora.deploy.map_command import run_map
from agora.robot_core import rle
from agora.robot_core.cells import UNMAPPED, encode_cells, is_free
from agora.robot_core.local_map import MapGeometry
from agora.schemas.common import PoseData
from agora.schemas.compute import Economy
from agora.schemas.mapping import LocalMapSubmission, ScanRecord, SubmissionReceipt
from agora.sim.floors import load_floor

pytestmark = pytest.mark.timeout(30)
GEOMETRY = MapGeometry(env_cells=336)


def _submission() -> LocalMapSubmission:
    """Local map (1, 1): free ground with a wall, seen from inside it (all within the camera's reach)."""
    cells = np.full((84, 84), UNMAPPED, dtype=np.uint8)
    cells[10:40, 10:40] = encode_cells(False, 2.0, error_scale=40.0)  # 0.76-1.36 m: within 0.48 m of (1.06, 1.06)
    cells[10:40, 40] = encode_cells(True, 2.0, error_scale=40.0)
    scan = ScanRecord(scan_id=0, pose=PoseData(x_m=1.06, y_m=1.06, theta_rad=0.0), error_cells2=2.0)
    return LocalMapSubmission(rid="r1", seq=0, index=(1, 1), cells_rle=rle.compress(cells), scans=[scan],
                              incarnation=1)


async def test_map_save_writes_the_aggregators_cells_as_a_map_server_map(open_bus, wait_routed, zenoh_router,
                                                                         mission, tmp_path: Path, capsys) -> None:
    store = MapStore(GEOMETRY, Economy(emax=40.0))
    aggregator = MapAggregator(open_bus("map-aggregator"), store, lockstep=False)
    task = asyncio.get_running_loop().create_task(aggregator.run())
    robot = open_bus("r1")
    try:
        await asyncio.wait_for(aggregator.started.wait(), 10)
        await wait_routed(robot, keys.map_submit("r1"), "queryable")
        receipt = await robot.ask(keys.map_submit("r1"), _submission(), expected=SubmissionReceipt, timeout_s=5)
        assert receipt.status == "accepted"
        args = build_parser().parse_args(["map", "save", str(tmp_path / "site.yaml"), "--mission", mission,
                                          "--connect", zenoh_router, "--origin", "-4", "2.5"])
        assert await run_map(args) == 0
        cells = store.area(0, 0, GEOMETRY.env_cells, GEOMETRY.env_cells)
    finally:
        aggregator.stop()
        await task
    said = capsys.readouterr().out
    assert "site.yaml" in said and "336 x 336 cells" in said
    floor = load_floor(tmp_path / "site.yaml")
    assert floor.origin_m == (-4.0, 2.5) and floor.cell_m == GEOMETRY.cell_m
    assert is_free(cells).sum() == 30 * 30  # what was sold, nothing more
    np.testing.assert_array_equal(~floor.occupied, is_free(cells))


def test_map_save_without_a_mesh_says_so_in_one_line(tmp_path: Path, capsys) -> None:
    from agora.agents.runtime.ports import free_loopback_port

    code = main(["map", "save", str(tmp_path / "m.yaml"), "--connect", f"tcp/127.0.0.1:{free_loopback_port()}",
                 "--timeout", "1"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and len(err) == 1 and "agora map save" in err[0]
    assert not (tmp_path / "m.yaml").exists()


def test_map_save_refuses_an_output_that_is_not_yaml(tmp_path: Path, capsys) -> None:
    assert main(["map", "save", str(tmp_path / "m.png")]) == 2
    assert "must end in .yaml" in capsys.readouterr().err
