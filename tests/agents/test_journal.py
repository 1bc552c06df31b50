"""The aggregator's durable log: a restarted aggregator rebuilds exactly the map it had,
and a resent submission is answered with its original receipt, never paid twice."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest

from agora.agents.aggregator.actor import MapAggregator
from agora.agents.aggregator.journal import Journal, JournalEntry, encode_record
from agora.agents.aggregator.store import MapStore
from agora.agents.runtime import keys
from agora.agents.runtime.local_bus import LocalNetwork
from agora.robot_core import rle
from agora.robot_core.cells import UNMAPPED, encode_cells
from agora.robot_core.local_map import MapGeometry
from agora.schemas.common import Ack, PoseData
from agora.schemas.compute import Economy
from agora.schemas.mapping import LocalMapSubmission, MapSummary, ScanRecord, SubmissionReceipt

pytestmark = pytest.mark.timeout(40)
GEOMETRY = MapGeometry(env_cells=168)


def _submission(rid: str, seq: int, index: tuple[int, int], *, error: float, rows: slice) -> LocalMapSubmission:
    grid = np.full((84, 84), UNMAPPED, dtype=np.uint8)
    grid[rows, 10:70] = encode_cells(False, error, error_scale=40.0)
    # Scans taken all over the local map: the data is what they saw.
    ox, oy = GEOMETRY.origin_cells(index)
    spots = [(a, b) for a in range(3) for b in range(3)]
    return LocalMapSubmission(rid=rid, seq=seq, index=index, cells_rle=rle.compress(grid),
                              scans=[ScanRecord(scan_id=10 * seq + k, error_cells2=error,
                                                pose=PoseData(x_m=(ox + 14 + 28 * a) * GEOMETRY.cell_m,
                                                              y_m=(oy + 14 + 28 * b) * GEOMETRY.cell_m, theta_rad=0))
                                     for k, (a, b) in enumerate(spots)])


SUBMISSIONS = [_submission("r1", 0, (0, 0), error=8.0, rows=slice(0, 30)),
               _submission("r2", 0, (1, 1), error=4.0, rows=slice(20, 60)),
               _submission("r1", 1, (0, 1), error=50.0, rows=slice(0, 10)),  # refused: above emax
               _submission("r1", 2, (1, 0), error=2.0, rows=slice(40, 84))]


async def _aggregator(network: LocalNetwork, journal_path) -> tuple[MapAggregator, asyncio.Task[None]]:
    actor = MapAggregator(network.bus(mission="j"), MapStore(GEOMETRY, Economy(emax=40.0)),
                          lockstep=False, journal=Journal(journal_path))
    task = asyncio.get_running_loop().create_task(actor.run())
    await asyncio.wait_for(actor.started.wait(), 10)
    return actor, task


async def test_restart_rebuilds_the_same_map_and_keeps_receipts(tmp_path, local_network):
    # On the in-process bus: over a router, the restarted aggregator's queryables must first be
    # routed to the robot (under load the robot's first ask came before them: NoResponder).
    robot = local_network.bus(mission="j")
    journal_path = tmp_path / "aggregator.journal"
    try:
        actor, task = await _aggregator(local_network, journal_path)
        receipts = [await robot.ask(keys.map_submit(s.rid), s, expected=SubmissionReceipt, timeout_s=5)
                    for s in SUBMISSIONS]
        assert [r.status for r in receipts] == ["accepted", "accepted", "refused", "accepted"]
        before = await robot.ask(keys.MAP_SUMMARY, Ack(), expected=MapSummary, timeout_s=5)
        actor.stop()
        await asyncio.wait_for(task, 10)

        actor, task = await _aggregator(local_network, journal_path)
        after = await robot.ask(keys.MAP_SUMMARY, Ack(), expected=MapSummary, timeout_s=5)
        assert after.map_sha256 == before.map_sha256 != ""
        assert after.revenue == before.revenue and after.accepted == before.accepted == 3
        resent = await robot.ask(keys.map_submit(SUBMISSIONS[0].rid), SUBMISSIONS[0], expected=SubmissionReceipt,
                                 timeout_s=5)
        assert resent == receipts[0]
        again = await robot.ask(keys.MAP_SUMMARY, Ack(), expected=MapSummary, timeout_s=5)
        assert again.revenue == before.revenue and again.duplicates == 1
        actor.stop()
        await asyncio.wait_for(task, 10)
    finally:
        robot.close()


@pytest.mark.parametrize("kept_bytes", [1, 7, 16, 40])  # inside the marker, the header, just it, the body
def test_a_torn_last_record_is_dropped_and_the_rest_replays(tmp_path, kept_bytes):
    path = tmp_path / "j.log"
    journal = Journal(path)
    for i, sub in enumerate(SUBMISSIONS[:2]):
        journal.append(JournalEntry(tick=i, submission=sub))
    journal.close()
    whole = path.stat().st_size
    with path.open("ab") as f:  # a crash in the middle of the third append
        f.write(encode_record(JournalEntry(tick=2, submission=SUBMISSIONS[2]))[:kept_bytes])
    entries = list(Journal(path).replay())
    assert [e.submission.rid for e in entries] == ["r1", "r2"]
    assert path.stat().st_size == whole
    store = MapStore(GEOMETRY, Economy(emax=40.0))
    for e in entries:
        store.submit(e.submission, tick=e.tick)
    direct = MapStore(GEOMETRY, Economy(emax=40.0))
    for sub in SUBMISSIONS[:2]:
        direct.submit(sub)
    assert store.map_sha256() == direct.map_sha256()


def test_fresh_journal_starts_a_new_mission(tmp_path):
    path = tmp_path / "j.log"
    journal = Journal(path)
    journal.append(JournalEntry(tick=0, submission=SUBMISSIONS[0]))
    journal.close()
    assert list(Journal(path, fresh=True).replay()) == []
