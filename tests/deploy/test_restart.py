"""Restarts lose nothing (issue 26, point 5): a robot daemon killed mid-mission and started again.

Router, world, map aggregator (with its journal), worker and robot r1 run as real
``agora`` processes. r1 explores and is paid; it is SIGKILLed and started again. The
new run draws a new incarnation, counts its seq from 0 again, and every one of those
submissions is decided as new data: the journal holds the second run's seq 0 as a
record of its own, no (robot, incarnation, seq) is decided twice, and the revenue
the aggregator reports is exactly what its decisions paid, each once.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import pytest

from agora.agents.aggregator.journal import Journal
from agora.agents.aggregator.store import MapStore, submission_key
from agora.robot_core.local_map import MapGeometry
from agora.schemas.compute import Economy
from tests.deploy.test_mesh import ENV_CELLS, START_S, TEST_S, _summary, running_mesh

pytestmark = pytest.mark.slow


@pytest.mark.timeout(TEST_S + 30)
async def test_a_robot_killed_and_restarted_has_its_new_submissions_applied_and_nothing_paid_twice(
        tmp_path: Path, asyncio_debug: None) -> None:
    journal = tmp_path / "aggregator.journal"
    async with running_mesh("restart", aggregator_args=("--journal", str(journal))) as (guard, bus, live, states):
        first = await guard.within(states.until(lambda s: s.revenue > 0), timeout_s=25.0,
                                   what="the first run earning")
        before = await _summary(bus)
        await guard.kill("r1")

        robot = guard.mesh.start_agent("robot", "--period", "0.02", actor_id="r1", name="r1-again")
        await guard.line(robot, "agora agent robot r1: running")
        second = await guard.within(
            states.until(lambda s: s.incarnation != first.incarnation and s.revenue > 0), timeout_s=START_S + 10,
            what="the second run earning")
        assert second.incarnation != 0 and first.incarnation != 0
        # The second run was paid (its receipts are its own): the aggregator paid r1 more.
        later = await _summary(bus)
        assert later.revenue["r1"] > before.revenue["r1"] and later.accepted > before.accepted
        await guard.stop("r1-again", "w1")
        final = await _summary(bus)
        await guard.stop("map-aggregator", "world", "router")
    assert not guard.tracebacks(), "\n".join(guard.tracebacks())

    entries = list(Journal(journal).replay())
    runs = Counter(e.submission.incarnation for e in entries if e.submission.rid == "r1")
    assert set(runs) == {first.incarnation, second.incarnation}, runs
    decided = [submission_key(e.submission) for e in entries]
    assert len(decided) == len(set(decided)), "a submission was decided twice"
    assert ("r1", second.incarnation, 0) in decided, "the restarted robot's seq 0 was taken as a resend"
    # The aggregator paid what its decisions earned, each once: replaying them gives the same books.
    replayed = MapStore(MapGeometry(env_cells=ENV_CELLS), Economy())
    receipts = [replayed.submit(e.submission, tick=e.tick) for e in entries]
    assert replayed.counts["duplicates"] == 0
    assert replayed.revenue["r1"] == pytest.approx(final.revenue["r1"])
    assert sum(r.revenue for r in receipts if r.incarnation == second.incarnation) > 0
    assert final.submissions == len(entries) and final.accepted == replayed.counts["accepted"]

