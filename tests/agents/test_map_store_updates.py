"""Updated submissions after a loop close (5.2.3, 3.2.2): the aggregator wipes the robot's
preliminary data, takes its revenue back and pays for the adjusted data, without losing
what other robots mapped in the same cells.

The 168x168-cell environment and ASCII grids of test_map_store ('.' free, '#' occupied).
"""

from __future__ import annotations

import asyncio

import numpy as np
import pytest

from agora.agents.aggregator.actor import MapAggregator
from agora.agents.aggregator.journal import Journal, JournalEntry
from agora.agents.aggregator.store import MapStore
from agora.agents.runtime import keys
from agora.deploy.loop_experiment import close_a_loop
from agora.robot_core.cells import UNMAPPED
from agora.robot_core.rle import compress
from agora.schemas.common import Ack, CommitRequest, PoseData
from agora.schemas.mapping import (
    LocalMapSubmission,
    MapSummary,
    ScanRecord,
    SubmissionReceipt,
    SyncRequest,
    SyncStatus,
)
from tests.agents.test_map_store import ECONOMY, GEOMETRY, ROOM, ROOM_CELLS, local, paid, patch, store

pytestmark = pytest.mark.timeout(30)
ROOM_H, ROOM_W = 5, 7


def sub(rid: str, seq: int, index: tuple[int, int], cells: np.ndarray, *, error: float, scans: list[int],
        updated: bool = False, x_m: float = 1.0) -> LocalMapSubmission:
    records = [ScanRecord(scan_id=k, pose=PoseData(x_m=x_m, y_m=1.0, theta_rad=0.0), error_cells2=error)
               for k in scans]
    return LocalMapSubmission(rid=rid, seq=seq, index=index, cells_rle=compress(cells), scans=records,
                              updated=updated)


def room_at(s: MapStore, x: int, y: int) -> np.ndarray:
    """The global cells where a ROOM drawn at global (x, y) would lie."""
    return s.area(x, y, x + ROOM_W, y + ROOM_H)


def test_an_update_replaces_the_preliminary_data_and_pays_the_difference():
    s = store()
    first = s.submit(sub("r1", 0, (1, 1), local(ROOM, error=20.0, at=(10, 10)), error=20.0, scans=[1, 2, 3]))
    # Loop closed: the same scans, shifted 4 cells and with less error.
    update = s.submit(sub("r1", 1, (1, 1), local(ROOM, error=4.0, at=(14, 10)), error=4.0, scans=[1, 2, 3],
                          updated=True, x_m=1.08))
    assert first.revenue == pytest.approx(paid(ROOM_CELLS, 20.0))
    assert update.status == "accepted" and update.revoked == [0]
    assert update.revenue_revoked == pytest.approx(first.revenue)
    assert update.cells_revoked == ROOM_CELLS
    assert update.cells_accepted == ROOM_CELLS
    assert update.revenue == pytest.approx(paid(ROOM_CELLS, 4.0) - paid(ROOM_CELLS, 20.0))
    assert s.revenue == {"r1": pytest.approx(paid(ROOM_CELLS, 4.0))}
    # The map is as if only the adjusted data had come: nothing is left where the room was drawn first.
    only_update = store()
    only_update.submit(sub("r1", 0, (1, 1), local(ROOM, error=4.0, at=(14, 10)), error=4.0, scans=[1, 2, 3]))
    assert s.map_sha256() == only_update.map_sha256()
    assert np.all(s.area(38, 38, 42, 43) == UNMAPPED)
    # The scans the aggregator reports are the adjusted ones.
    assert [(r.scan_id, r.pose.x_m) for r in s.scans] == [(1, 1.08), (2, 1.08), (3, 1.08)]
    for i in range(GEOMETRY.maps_per_axis):
        for j in range(GEOMETRY.maps_per_axis):
            ox, oy = GEOMETRY.origin_cells((i, j))
            np.testing.assert_array_equal(s.local_map((i, j)), s.area(ox, oy, ox + 84, oy + 84))


def test_other_robots_data_in_the_wiped_cells_comes_back():
    s = store()
    s.submit(sub("r2", 0, (1, 1), local(ROOM, error=10.0, at=(10, 10)), error=10.0, scans=[50]))  # r2 first
    s.submit(sub("r1", 0, (1, 1), local(ROOM, error=5.0, at=(10, 10)), error=5.0, scans=[1]))     # r1 better
    s.submit(sub("r3", 0, (1, 1), local(ROOM, error=8.0, at=(10, 30)), error=8.0, scans=[70]))    # r3 elsewhere
    s.submit(sub("r3", 1, (1, 1), local(ROOM, error=7.0, at=(10, 10)), error=7.0, scans=[71]))    # r3 worse than r1
    assert np.array_equal(room_at(s, 38, 38), patch(ROOM, error=5.0))
    revenue_before = {rid: s.revenue[rid] for rid in ("r2", "r3")}
    update = s.submit(sub("r1", 1, (1, 1), local(ROOM, error=2.0, at=(40, 40)), error=2.0, scans=[1],
                          updated=True))
    assert update.revoked == [0] and update.cells_revoked == ROOM_CELLS
    # The best of what others offered there is back: r3's error-7 data, which r1's had beaten.
    assert np.array_equal(room_at(s, 38, 38), patch(ROOM, error=7.0))
    assert np.array_equal(room_at(s, 38, 58), patch(ROOM, error=8.0))
    assert np.array_equal(room_at(s, 68, 68), patch(ROOM, error=2.0))
    # Others are neither charged nor paid again for data a wipe brings back.
    assert {rid: s.revenue[rid] for rid in ("r2", "r3")} == revenue_before


def test_data_copied_from_the_aggregator_does_not_bring_the_preliminary_data_back():
    s = store()
    s.submit(sub("r1", 0, (1, 1), local(ROOM, error=5.0, at=(10, 10)), error=5.0, scans=[1]))
    # r2 synced r1's room into its local map and adds a room of its own next to it.
    copied = local(ROOM, error=5.0, at=(10, 10))
    copied[30:35, 10:17] = patch(ROOM, error=9.0)
    r2 = s.submit(sub("r2", 0, (1, 1), copied, error=9.0, scans=[50]))
    assert r2.cells_accepted == ROOM_CELLS  # it sold only its own room
    s.submit(sub("r1", 1, (1, 1), local(ROOM, error=2.0, at=(40, 40)), error=2.0, scans=[1], updated=True))
    assert np.all(room_at(s, 38, 38) == UNMAPPED)
    assert np.array_equal(room_at(s, 38, 58), patch(ROOM, error=9.0))


def test_only_the_submissions_sharing_scans_are_replaced():
    s = store()
    a = s.submit(sub("r1", 0, (0, 0), local(ROOM, error=12.0, at=(10, 10)), error=12.0, scans=[1, 2]))
    b = s.submit(sub("r1", 1, (2, 2), local(ROOM, error=15.0, at=(10, 10)), error=15.0, scans=[3, 4]))
    c = s.submit(sub("r1", 2, (2, 0), local(ROOM, error=16.0, at=(10, 10)), error=16.0, scans=[5]))
    update = s.submit(sub("r1", 3, (1, 1), local(ROOM, error=3.0, at=(50, 50)), error=3.0, scans=[1, 2, 3, 4],
                          updated=True))
    assert sorted(update.revoked) == [0, 1]
    assert update.revenue_revoked == pytest.approx(a.revenue + b.revenue)
    assert np.all(room_at(s, 10, 10) == UNMAPPED) and np.all(room_at(s, 66, 66) == UNMAPPED)
    assert np.array_equal(room_at(s, 66, 10), patch(ROOM, error=16.0))  # submission 2 stays
    assert s.revenue["r1"] == pytest.approx(c.revenue + paid(ROOM_CELLS, 3.0))
    assert sorted(r.scan_id for r in s.scans) == [1, 2, 3, 4, 5]


def test_a_second_loop_close_replaces_the_first_update():
    s = store()
    s.submit(sub("r1", 0, (1, 1), local(ROOM, error=20.0, at=(10, 10)), error=20.0, scans=[1, 2]))
    s.submit(sub("r1", 1, (1, 1), local(ROOM, error=6.0, at=(12, 10)), error=6.0, scans=[1, 2], updated=True))
    again = s.submit(sub("r1", 2, (1, 1), local(ROOM, error=3.0, at=(14, 10)), error=3.0, scans=[1, 2],
                         updated=True))
    assert again.revoked == [1]
    assert s.revenue["r1"] == pytest.approx(paid(ROOM_CELLS, 3.0))
    assert np.array_equal(room_at(s, 42, 38), patch(ROOM, error=3.0))
    assert np.count_nonzero(s.area(0, 0, 168, 168) != UNMAPPED) == ROOM_CELLS


def test_cells_another_robot_regained_in_a_wipe_are_wiped_when_it_updates_too():
    s = store()
    s.submit(sub("r1", 0, (1, 1), local(ROOM, error=5.0, at=(10, 10)), error=5.0, scans=[1]))
    s.submit(sub("r2", 0, (1, 1), local(ROOM, error=10.0, at=(10, 10)), error=10.0, scans=[50]))  # beaten
    s.submit(sub("r1", 1, (1, 1), local(ROOM, error=2.0, at=(40, 40)), error=2.0, scans=[1], updated=True))
    assert np.array_equal(room_at(s, 38, 38), patch(ROOM, error=10.0))  # r2's is back ...
    s.submit(sub("r2", 1, (1, 1), local(ROOM, error=4.0, at=(10, 50)), error=4.0, scans=[50], updated=True))
    assert np.all(room_at(s, 38, 38) == UNMAPPED)  # ... and goes when r2 corrects it
    assert np.array_equal(room_at(s, 38, 78), patch(ROOM, error=4.0))


# ---------------------------------------------------------------- refusals and resends


@pytest.mark.parametrize(("make", "mention"), [
    (lambda: sub("r1", 5, (1, 1), local(ROOM, error=3.0), error=3.0, scans=[99], updated=True),
     "no earlier accepted submission of 'r1' carries any of its scans (99)"),
    (lambda: sub("r2", 5, (1, 1), local(ROOM, error=3.0), error=3.0, scans=[1], updated=True),
     "no earlier accepted submission of 'r2'"),
    (lambda: sub("r1", 5, (1, 1), local(ROOM, error=3.0), error=3.0, scans=[], updated=True),
     "must carry the scans it replaces"),
    (lambda: sub("r1", 5, (1, 1), local(ROOM, error=3.0), error=3.0, scans=[7], updated=True),
     "no earlier accepted"),  # scan 7 was only in a refused submission
    (lambda: sub("r1", 5, (1, 1), local(ROOM, error=30.0), error=45.0, scans=[1, 2], updated=True), "emax"),
    (lambda: sub("r1", 5, (1, 1), local(ROOM, error=3.0), error=3.0, scans=[1], updated=True),
     "replaces submission 0, whose scans 2 it does not carry"),
])
def test_an_update_that_replaces_nothing_is_refused_and_changes_nothing(make, mention):
    s = store()
    s.register("r3")
    s.submit(sub("r1", 0, (1, 1), local(ROOM, error=10.0, at=(20, 20)), error=10.0, scans=[1, 2]))
    s.submit(sub("r1", 1, (1, 1), local(ROOM, error=50.0), error=50.0, scans=[7]))  # refused: above emax
    s.sync("r3", (1, 1))
    before = (s.map_sha256(), dict(s.revenue), list(s.scans))
    receipt = s.submit(make())
    assert receipt.status == "refused" and mention in receipt.reason
    assert (receipt.revenue, receipt.revoked, receipt.cells_revoked) == (0.0, [], 0)
    assert (s.map_sha256(), dict(s.revenue), list(s.scans)) == before
    assert all(c.revoked_by is None for c in s.contributions)
    assert s.sync("r3", (1, 1)) == (False, None)


def test_a_resent_update_gets_its_receipt_and_takes_nothing_back_twice():
    s = store()
    s.submit(sub("r1", 0, (1, 1), local(ROOM, error=20.0, at=(10, 10)), error=20.0, scans=[1]))
    update = sub("r1", 1, (1, 1), local(ROOM, error=4.0, at=(14, 10)), error=4.0, scans=[1], updated=True)
    first = s.submit(update, tick=5)
    state = (s.map_sha256(), dict(s.revenue))
    again = s.submit(update, tick=9)
    assert again == first and again.tick == 5
    assert (s.map_sha256(), dict(s.revenue)) == state
    assert s.counts["duplicates"] == 1


def test_other_robots_are_told_of_the_wiped_and_the_new_cells():
    s = store()
    s.register("r2")
    s.submit(sub("r1", 0, (1, 1), local(ROOM, error=20.0, at=(10, 10)), error=20.0, scans=[1]))  # global 38..45
    s.sync("r2", (1, 1))
    s.submit(sub("r1", 1, (1, 1), local(ROOM, error=4.0, at=(60, 60)), error=4.0, scans=[1], updated=True))
    assert s.sync("r2", (1, 1)) == (True, (38, 38, 88 + ROOM_W, 88 + ROOM_H))


# ---------------------------------------------------------------- replay


SEQUENCE = [
    sub("r2", 0, (1, 1), local(ROOM, error=10.0, at=(10, 10)), error=10.0, scans=[50]),
    sub("r1", 0, (1, 1), local(ROOM, error=5.0, at=(10, 10)), error=5.0, scans=[1, 2]),
    sub("r1", 1, (2, 1), local(ROOM, error=9.0, at=(5, 20)), error=9.0, scans=[3]),  # within 0.45 m of (1, 1) m
    sub("r1", 2, (1, 1), local(ROOM, error=2.0, at=(30, 30)), error=2.0, scans=[1, 2, 3], updated=True),
    sub("r1", 3, (1, 1), local(ROOM, error=2.0), error=2.0, scans=[42], updated=True),  # refused
]


def test_the_journal_replays_updates_to_the_same_map(tmp_path):
    live = store()
    journal = Journal(tmp_path / "a.journal")
    receipts = []
    for tick, submission in enumerate(SEQUENCE):
        journal.append(JournalEntry(tick=tick, submission=submission))
        receipts.append(live.submit(submission, tick=tick))
    journal.close()
    assert [r.status for r in receipts] == ["accepted"] * 4 + ["refused"]
    assert sorted(receipts[3].revoked) == [0, 1]
    replayed = store()
    for entry in Journal(tmp_path / "a.journal").replay():
        replayed.submit(entry.submission, tick=entry.tick)
    assert replayed.map_sha256() == live.map_sha256()
    assert replayed.revenue == live.revenue and replayed.scans == live.scans
    assert replayed.receipts == live.receipts


async def test_an_aggregator_restarted_from_its_journal_keeps_the_update(tmp_path, local_network):
    robot = local_network.bus(mission="u")
    path = tmp_path / "aggregator.journal"

    async def start() -> tuple[MapAggregator, asyncio.Task[None]]:
        actor = MapAggregator(local_network.bus(mission="u"), MapStore(GEOMETRY, ECONOMY),
                              lockstep=False, journal=Journal(path))
        task = asyncio.get_running_loop().create_task(actor.run())
        await asyncio.wait_for(actor.started.wait(), 10)
        return actor, task

    try:
        actor, task = await start()
        receipts = [await robot.ask(keys.map_submit(s.rid), s, expected=SubmissionReceipt, timeout_s=5)
                    for s in SEQUENCE]
        assert [r.status for r in receipts] == ["accepted"] * 4 + ["refused"]
        assert receipts[3].revoked == [0, 1] and receipts[3].revenue_revoked > 0
        before = await robot.ask(keys.MAP_SUMMARY, Ack(), expected=MapSummary, timeout_s=5)
        actor.stop()
        await asyncio.wait_for(task, 10)
        actor, task = await start()
        after = await robot.ask(keys.MAP_SUMMARY, Ack(), expected=MapSummary, timeout_s=5)
        assert after.map_sha256 == before.map_sha256
        assert after.revenue == pytest.approx(before.revenue)
        assert sorted(s.scan_id for s in after.scans) == [1, 2, 3, 50]
        resent = await robot.ask(keys.map_submit(SEQUENCE[3].rid), SEQUENCE[3], expected=SubmissionReceipt, timeout_s=5)
        assert resent == receipts[3]
        actor.stop()
        await asyncio.wait_for(task, 10)
    finally:
        robot.close()


async def test_in_lockstep_an_update_staged_before_its_preliminary_data_still_replaces_it(local_network):
    """Arrival order within a tick does not matter: the barrier commits by (robot, seq)."""
    robot = local_network.bus(mission="l")
    actor = MapAggregator(local_network.bus(mission="l"), MapStore(GEOMETRY, ECONOMY), lockstep=True)
    task = asyncio.get_running_loop().create_task(actor.run())
    try:
        await asyncio.wait_for(actor.started.wait(), 10)
        for s in (SEQUENCE[3], SEQUENCE[2], SEQUENCE[1], SEQUENCE[0]):  # reversed
            staged = await robot.ask(keys.map_submit(s.rid), s, expected=SubmissionReceipt, timeout_s=5)
            assert staged.status == "staged"
        await robot.ask(keys.clock_commit(actor.id), CommitRequest(tick=1), expected=Ack, timeout_s=5)
        status = await robot.ask(keys.map_sync("r1"), SyncRequest(rid="r1", index=(1, 1)), expected=SyncStatus,
                                 timeout_s=5)
        by_seq = {r.seq: r for r in status.receipts}
        assert by_seq[2].status == "accepted" and by_seq[2].revoked == [0, 1] and by_seq[2].tick == 1
        direct = store()
        for s in SEQUENCE[:4]:
            direct.submit(s, tick=1)
        summary = await robot.ask(keys.MAP_SUMMARY, Ack(), expected=MapSummary, timeout_s=5)
        assert summary.map_sha256 == direct.map_sha256()
        assert summary.replaced_scans == direct.replaced_scans() and len(summary.replaced_scans) == 3
        actor.stop()
        await asyncio.wait_for(task, 10)
    finally:
        robot.close()


# ---------------------------------------------------------------- a whole loop close


@pytest.mark.slow
def test_loop_closes_make_the_aggregators_map_and_scans_truer():
    """A robot maps a pillared floor along a dead-reckoned path, selling each local map as it
    leaves it; then it closes the loop on a supervisor, redraws and resubmits (5.2.3)."""
    runs = [close_a_loop(seed) for seed in range(4)]
    for r in runs:
        assert len(r.sold) >= 3 and set(r.changed) == set(r.sold)
        assert all(x.status == "accepted" for x in r.receipts), [x.reason for x in r.receipts]
        assert sorted(q for x in r.receipts for q in x.revoked) == list(range(len(r.sold)))
        assert r.after["avg_map_error"] < r.before["avg_map_error"]  # adjusted data carries less error ...
        assert r.after["revenue"] > r.before["revenue"]  # ... so it earns more, net of what was taken back

    def mean(values) -> float:
        return float(np.mean(list(values)))

    assert mean(r.scans["scan_error_adjusted_m"] for r in runs) \
        < 0.9 * mean(r.scans["scan_error_before_adjustment_m"] for r in runs)
    # fig. 5.18: a single loop can do worse; on average the map agrees better with the floor.
    assert mean(r.after["occupancy_agreement"] for r in runs) > mean(r.before["occupancy_agreement"] for r in runs)
