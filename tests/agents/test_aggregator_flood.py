"""One flooding client cannot grow the aggregator without bound: past a robot id's staging
budget within a tick it is told ``busy`` (and the honest robot is not), and what it sends that
is refused leaves nothing behind: no receipt, no journal record."""

from __future__ import annotations

import asyncio
import dataclasses

import numpy as np
import pytest

from agora.agents.aggregator import actor as actor_module
from agora.agents.aggregator import store as store_module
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


async def test_a_flood_of_valid_submissions_under_one_identity_keeps_a_bounded_window_and_is_never_paid_twice(
        open_bus, wait_routed, monkeypatch) -> None:
    # Issue 26, point 7: what the aggregator keeps per run of a robot is bounded. A client holding a robot's
    # identity may send valid data (that is real data: it is accepted); its receipts are kept for the last
    # DEDUP_WINDOW seqs of the run, and a resend from before the window is refused, never paid again.
    monkeypatch.setattr(store_module, "DEDUP_WINDOW", 4)
    monkeypatch.setattr(actor_module, "PENDING_ROBOTS", 3)
    aggregator = MapAggregator(open_bus("aggregator"), MapStore(MapGeometry(env_cells=168), Economy(emax=40.0)),
                               lockstep=False)
    task = asyncio.get_running_loop().create_task(aggregator.run())
    flooder = open_bus("flooder")
    try:
        await asyncio.wait_for(aggregator.started.wait(), WAIT_S)
        await wait_routed(flooder, keys.map_submit("mallory"), "queryable")

        async def submit(sub):
            try:
                return await flooder.ask(keys.map_submit(sub.rid), sub, expected=SubmissionReceipt, timeout_s=WAIT_S)
            except RemoteError as exc:
                return exc.error

        receipts = [await submit(_submission("mallory", seq, error=1.0)) for seq in range(10)]
        assert [r.status for r in receipts] == ["accepted"] * 10
        assert sorted(aggregator.store.receipts) == [("mallory", 0, seq) for seq in range(6, 10)]
        assert await submit(_submission("mallory", 8, error=1.0)) == receipts[8]  # within the window
        old = await submit(_submission("mallory", 2, error=1.0))  # before it: refused, not applied again
        assert (old.code, old.field) == ("backwards", "seq")
        summary = await flooder.ask(keys.MAP_SUMMARY, Ack(), expected=MapSummary, timeout_s=WAIT_S)
        assert summary.accepted == 10 and summary.revenue["mallory"] == pytest.approx(sum(r.revenue for r in receipts))
        # Refused submissions under ever new runs leave no run behind.
        for incarnation in range(1, 50):
            refused = dataclasses.replace(_submission("mallory", 0, error=1e6), incarnation=incarnation)
            assert (await submit(refused)).status == "refused"
        assert aggregator.table_sizes()["runs"] == 1 and aggregator.table_sizes()["receipts"] == 4
    finally:
        aggregator.stop()
        await asyncio.wait_for(task, WAIT_S)


async def test_receipts_are_kept_for_a_bounded_number_of_robots_and_staging_is_bounded_in_total(
        open_bus, wait_routed, monkeypatch) -> None:
    monkeypatch.setattr(actor_module, "PENDING_ROBOTS", 3)
    monkeypatch.setattr(actor_module, "STAGED_TOTAL", 5)
    aggregator = MapAggregator(open_bus("aggregator"), MapStore(MapGeometry(env_cells=168), Economy(emax=40.0)),
                               lockstep=True)
    task = asyncio.get_running_loop().create_task(aggregator.run())
    flooder = open_bus("flooder")
    try:
        await asyncio.wait_for(aggregator.started.wait(), WAIT_S)
        await wait_routed(flooder, keys.map_submit("m0"), "queryable")

        async def submit(rid):
            try:
                sub = _submission(rid, 0, error=1.0)
                return (await flooder.ask(keys.map_submit(rid), sub, expected=SubmissionReceipt,
                                          timeout_s=WAIT_S)).status
            except RemoteError as exc:
                return exc.error.code

        # Many invented ids in one tick: five are staged, the rest told busy at once.
        assert [await submit(f"m{k}") for k in range(8)] == ["staged"] * 5 + ["busy"] * 3
        await flooder.ask(keys.clock_commit("map-aggregator"), CommitRequest(tick=1), expected=Ack, timeout_s=WAIT_S)
        # Receipts wait for the three ids decided last; m0 and m1's are forgotten (they would resend).
        assert sorted(aggregator.pending_receipts) == ["m2", "m3", "m4"]
        status = await flooder.ask(keys.map_sync("m0"), SyncRequest(rid="m0", index=(0, 0)), expected=SyncStatus,
                                   timeout_s=WAIT_S)
        assert status.receipts == []
        resent = await flooder.ask(keys.map_submit("m0"), _submission("m0", 0, error=1.0),
                                   expected=SubmissionReceipt, timeout_s=WAIT_S)
        assert resent.status == "accepted"  # the original receipt, on the resend
        assert aggregator.table_sizes()["staged"] == 0
    finally:
        aggregator.stop()
        await asyncio.wait_for(task, WAIT_S)
