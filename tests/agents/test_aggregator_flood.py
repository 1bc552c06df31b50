"""One flooding client cannot grow the aggregator without bound: past a robot id's staging
budget within a tick it is told ``busy`` (and the honest robot is not), and what it sends that
is refused leaves nothing behind: no receipt, no journal record."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest

from agora.agents.aggregator.actor import STAGED_PER_ROBOT, MapAggregator
from agora.agents.aggregator.journal import Journal
from agora.agents.aggregator.store import MapStore
from agora.agents.runtime import keys
from agora.agents.runtime.bus import RemoteError
from agora.robot_core import rle
from agora.robot_core.cells import UNMAPPED, encode_cells
from agora.robot_core.local_map import MapGeometry
from agora.schemas.common import Ack, CommitRequest, PoseData
from agora.schemas.compute import Economy
from agora.schemas.mapping import LocalMapSubmission, MapSummary, ScanRecord, SubmissionReceipt, SyncRequest, SyncStatus

pytestmark = pytest.mark.timeout(40)
WAIT_S = 10.0


def _submission(rid: str, seq: int, *, error: float) -> LocalMapSubmission:
    grid = np.full((84, 84), UNMAPPED, dtype=np.uint8)
    grid[10:30, 10:30] = encode_cells(False, min(error, 40.0), error_scale=40.0)
    return LocalMapSubmission(rid=rid, seq=seq, index=(0, 0), cells_rle=rle.compress(grid),
                              scans=[ScanRecord(scan_id=seq, pose=PoseData(x_m=0.5, y_m=0.5, theta_rad=0.0),
                                                error_cells2=error)])


async def test_a_flooding_robot_id_is_busy_past_its_budget_and_its_refusals_leave_nothing(
        open_bus, wait_routed, tmp_path) -> None:
    journal_path = tmp_path / "aggregator.journal"
    aggregator = MapAggregator(open_bus("aggregator"), MapStore(MapGeometry(env_cells=168), Economy(emax=40.0)),
                               lockstep=True, journal=Journal(journal_path))
    task = asyncio.get_running_loop().create_task(aggregator.run())
    flooder, honest = open_bus("flooder"), open_bus("honest")
    try:
        await asyncio.wait_for(aggregator.started.wait(), WAIT_S)
        await wait_routed(flooder, keys.map_submit("mallory"), "queryable")

        async def submit(bus, sub):
            try:
                receipt = await bus.ask(keys.map_submit(sub.rid), sub, expected=SubmissionReceipt, timeout_s=WAIT_S)
                return receipt.status
            except RemoteError as exc:
                return exc.error.code

        # Tick 1: invalid submissions (above emax), more than the staging budget.
        answers = [await submit(flooder, _submission("mallory", seq, error=1e6))
                   for seq in range(STAGED_PER_ROBOT + 5)]
        assert answers == ["staged"] * STAGED_PER_ROBOT + ["busy"] * 5
        assert await submit(honest, _submission("r1", 0, error=1.0)) == "staged"  # r1 has its own budget
        await honest.ask(keys.clock_commit("map-aggregator"), CommitRequest(tick=1), expected=Ack, timeout_s=WAIT_S)

        # Committed: the refusals are neither kept as receipts nor journaled; r1's submission is both.
        assert set(aggregator.store.receipts) == {("r1", 0, 0)}
        size_after_tick_1 = journal_path.stat().st_size
        status = await honest.ask(keys.map_sync("r1"), SyncRequest(rid="r1", index=(0, 0)), expected=SyncStatus,
                                  timeout_s=WAIT_S)
        assert [r.status for r in status.receipts] == ["accepted"]

        # Tick 2: the budget is back, and a second round of refusals grows nothing.
        answers = [await submit(flooder, _submission("mallory", 100 + seq, error=1e6)) for seq in range(3)]
        assert answers == ["staged"] * 3
        await honest.ask(keys.clock_commit("map-aggregator"), CommitRequest(tick=2), expected=Ack, timeout_s=WAIT_S)
        assert journal_path.stat().st_size == size_after_tick_1
        summary = await honest.ask(keys.MAP_SUMMARY, Ack(), expected=MapSummary, timeout_s=WAIT_S)
        assert (summary.accepted, summary.refused, summary.busy) == (1, STAGED_PER_ROBOT + 3, 5)
        assert len(aggregator.pending_receipts["mallory"]) == STAGED_PER_ROBOT + 3  # until it syncs (at most 256)
    finally:
        aggregator.stop()
        await asyncio.wait_for(task, WAIT_S)
