"""The Map Aggregator actor's logic on the in-process bus (3.2.1, 3.2.2): no router needed.

It buys map data: a submission is accepted and paid (less for data with more error),
a resend is answered with the original receipt and never paid twice, a payload naming
another robot than its key is refused as forged, data no robot could have seen is
refused as unphysical, and nothing refused changes the map. The same rules over a real
router are in tests/agents/test_trust.py and the whole missions.
"""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator, Callable

import numpy as np
import pytest

from agora.agents.aggregator.actor import MapAggregator
from agora.agents.aggregator.store import MapStore
from agora.agents.runtime import keys
from agora.agents.runtime.bus import RemoteError
from agora.agents.runtime.local_bus import LocalBus
from agora.robot_core import rle
from agora.robot_core.cells import UNMAPPED, encode_cells
from agora.robot_core.local_map import MapGeometry
from agora.schemas.common import Ack, PoseData
from agora.schemas.compute import Economy
from agora.schemas.mapping import LocalMapSubmission, MapSummary, ScanRecord, SubmissionReceipt

pytestmark = pytest.mark.timeout(30)
GEOMETRY = MapGeometry(env_cells=168)
ECONOMY = Economy(emax=40.0)
WAIT_S = 10.0


def patch(*, rid: str = "r1", seq: int = 0, error: float = 2.0, at: int = 10,
          scans: list[ScanRecord] | None = None) -> LocalMapSubmission:
    """A 20-cell square of free ground in local map (1, 1), seen from its middle (within the camera's reach)."""
    cells = np.full((84, 84), UNMAPPED, dtype=np.uint8)
    cells[at:at + 20, at:at + 20] = encode_cells(False, error, error_scale=ECONOMY.emax)
    middle_m = (28 + at + 10) * 0.02
    if scans is None:
        scans = [ScanRecord(scan_id=seq, pose=PoseData(x_m=middle_m, y_m=middle_m, theta_rad=0.0),
                            error_cells2=error)]
    return LocalMapSubmission(rid=rid, seq=seq, index=(1, 1), cells_rle=rle.compress(cells), scans=scans,
                              incarnation=3)


@pytest.fixture
async def market(open_local_bus: Callable[..., LocalBus]) -> AsyncIterator[tuple[MapAggregator, LocalBus]]:
    aggregator = MapAggregator(open_local_bus("map-aggregator"), MapStore(GEOMETRY, ECONOMY), lockstep=False)
    task = asyncio.get_running_loop().create_task(aggregator.run())
    await asyncio.wait_for(aggregator.started.wait(), WAIT_S)
    try:
        yield aggregator, open_local_bus("r1")
    finally:
        aggregator.stop()
        await asyncio.wait_for(task, WAIT_S)


async def submit(robot: LocalBus, msg: LocalMapSubmission, *, rid: str = "r1") -> SubmissionReceipt:
    return await robot.ask(keys.map_submit(rid), msg, expected=SubmissionReceipt, timeout_s=WAIT_S)


async def summary(robot: LocalBus) -> MapSummary:
    return await robot.ask(keys.MAP_SUMMARY, Ack(), expected=MapSummary, timeout_s=WAIT_S)


async def test_new_data_is_accepted_and_paid_and_better_data_earns_more(market) -> None:
    _, robot = market
    empty = await summary(robot)

    precise = await submit(robot, patch(seq=0, error=1.0, at=10))
    rough = await submit(robot, patch(seq=1, error=30.0, at=50))

    assert (precise.status, rough.status) == ("accepted", "accepted")
    assert precise.cells_accepted == rough.cells_accepted == 400
    assert precise.revenue > rough.revenue > 0  # km · n · (1 − e / emax)
    after = await summary(robot)
    assert after.accepted == 2 and after.map_sha256 != empty.map_sha256
    assert after.revenue["r1"] == pytest.approx(precise.revenue + rough.revenue)


async def test_a_resend_gets_the_original_receipt_and_is_never_paid_twice(market) -> None:
    _, robot = market
    first = await submit(robot, patch(seq=0))
    map_after_first = (await summary(robot)).map_sha256

    again = await submit(robot, patch(seq=0))

    assert again == first
    after = await summary(robot)
    assert after.duplicates == 1 and after.accepted == 1
    assert after.revenue["r1"] == pytest.approx(first.revenue)
    assert after.map_sha256 == map_after_first


@pytest.mark.parametrize(("key_rid", "msg", "code", "field"), [
    ("r2", patch(rid="r1"), "forged", "rid"),
    ("r1", patch(scans=[]), "unphysical", "scans"),
    ("r1", patch(scans=[ScanRecord(scan_id=0, pose=PoseData(x_m=3.0, y_m=3.0, theta_rad=0.0), error_cells2=2.0)]),
     "unphysical", "cells_rle"),  # cells its own scans do not support
], ids=["another-robots-key", "no-scans", "seen-from-too-far"])
async def test_forged_and_unphysical_submissions_are_refused_and_change_nothing(
        market, key_rid: str, msg: LocalMapSubmission, code: str, field: str) -> None:
    aggregator, robot = market
    empty = await summary(robot)

    with pytest.raises(RemoteError) as info:
        await submit(robot, msg, rid=key_rid)

    assert (info.value.error.code, info.value.error.field) == (code, field)
    after = await summary(robot)
    assert after.map_sha256 == empty.map_sha256 and after.accepted == 0 and after.revenue == {}
    assert after.refusals == {code: 1}
    # One bad message never stops an actor: the next honest one is bought.
    assert (await submit(robot, patch(seq=5))).status == "accepted"
    assert aggregator.failure is None
