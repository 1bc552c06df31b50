"""A nemesis over a real mesh: faults at seeded moments during one free-running mission.

Real processes on loopback (router, world, Map Aggregator with a journal, a worker, two
robots). At moments drawn from a seeded generator (counted in the robots' own iterations,
not in seconds) the nemesis SIGKILLs and restarts the aggregator, SIGSTOPs and SIGCONTs a
robot, SIGKILLs and restarts the worker, and kills and restarts the router, in a seeded
order. A checker then reads the aggregator's journal and what the robots said of
themselves: every accepted submission persisted exactly once, no revenue paid twice, no
robot stopped by another's fault, and the map still grew after the last fault.
"""

from __future__ import annotations

import asyncio
import os
import signal
import uuid
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from agora.agents.aggregator.journal import Journal
from agora.agents.aggregator.store import MapStore
from agora.agents.runtime import keys
from agora.agents.runtime.bus import Bus, BusError
from agora.agents.runtime.zenoh_config import client_config
from agora.robot_core.local_map import MapGeometry
from agora.schemas.common import Ack
from agora.schemas.compute import Economy
from agora.schemas.mapping import MapSummary
from agora.schemas.robot import RobotState
from tests.conftest import scaled_s
from tests.deploy.procs import Daemon, Mesh

pytestmark = pytest.mark.slow

SEED = int(os.environ.get("AGORA_NEMESIS_SEED", "7"))
"""The nemesis's generator: which fault comes when. Another seed is another schedule."""
ROBOTS = ("r1", "r2")
ENV_CELLS = 504
EMAX = 40.0
STEP_S = 30.0
"""Deadline for one step of the test (a daemon coming up, the robots getting on again)."""
FAULTS = ("kill-aggregator", "stop-robot", "kill-worker", "restart-router")


class Robots:
    """The latest state each robot published, with a change event."""

    def __init__(self, bus: Bus) -> None:
        self.latest: dict[str, RobotState] = {}
        self._changed = asyncio.Event()
        for rid in ROBOTS:
            bus.subscribe(keys.robot_state(rid), self._on_state, expected=RobotState)

    def _on_state(self, _key: str, state: RobotState) -> None:
        self.latest[state.rid] = state
        self._changed.set()

    def tick(self, rid: str) -> int:
        state = self.latest.get(rid)
        return -1 if state is None else state.tick

    async def until(self, predicate: Callable[[], bool], *, what: str, mesh: Mesh) -> None:
        try:
            async with asyncio.timeout(STEP_S):
                while not predicate():
                    self._changed.clear()
                    await self._changed.wait()
        except TimeoutError:
            pytest.fail(f"{what}: not within {STEP_S} s\n{mesh.report()}")

    async def advance(self, rid: str, iterations: int, *, mesh: Mesh) -> None:
        start = self.tick(rid)
        await self.until(lambda: self.tick(rid) >= start + iterations,
                         what=f"{rid} running {iterations} iterations past {start}", mesh=mesh)


async def _line(daemon: Daemon, needle: str) -> None:
    await asyncio.to_thread(daemon.wait_line, needle, timeout_s=STEP_S)


async def _summary(bus: Bus, robots: Robots, mesh: Mesh) -> MapSummary:
    """The aggregator's summary; asked again after the robots' next iteration while it (or the
    router) is still coming back."""
    for _ in range(100):
        try:
            return await bus.ask(keys.MAP_SUMMARY, Ack(), expected=MapSummary, timeout_s=2.0)
        except BusError:
            await robots.advance("r1", 1, mesh=mesh)
    pytest.fail(f"no map summary after 100 tries\n{mesh.report()}")


def _kill(daemon: Daemon) -> None:
    os.kill(daemon.pid, signal.SIGKILL)
    assert daemon.wait_exit(timeout_s=10.0) == -signal.SIGKILL, daemon.report()


async def _nemesis(fault: str, mesh: Mesh, robots: Robots, rng: np.random.Generator) -> None:
    if fault == "kill-aggregator":
        _kill(mesh.daemons["map-aggregator"])
        await _line(mesh.restart("map-aggregator"), "map-aggregator: running")
    elif fault == "stop-robot":
        rid = str(rng.choice(ROBOTS))
        other = next(r for r in ROBOTS if r != rid)
        frozen = mesh.daemons[rid]
        os.kill(frozen.pid, signal.SIGSTOP)
        try:  # frozen well inside the liveliness lease: the others go on, it is not dropped
            await robots.advance(other, int(rng.integers(10, 30)), mesh=mesh)
        finally:
            os.kill(frozen.pid, signal.SIGCONT)
        await robots.advance(rid, 5, mesh=mesh)
    elif fault == "kill-worker":
        _kill(mesh.daemons["w1"])
        await _line(mesh.restart("w1"), "worker w1: running")
    elif fault == "restart-router":
        _kill(mesh.daemons["router"])
        await _line(mesh.restart("router"), "agora router ")
    else:
        raise AssertionError(fault)


@pytest.mark.timeout(240)
async def test_faults_at_seeded_moments_lose_nothing_pay_nothing_twice_and_stop_no_robot(tmp_path: Path,
                                                                                    wait_routed) -> None:
    rng = np.random.default_rng(SEED)
    order = [FAULTS[i] for i in rng.permutation(len(FAULTS))]
    journal = tmp_path / "map.journal"
    with Mesh(f"nemesis-{os.getpid()}-{uuid.uuid4().hex[:8]}") as mesh:
        await _line(mesh.start_router(), "agora router ")
        async with Bus.open(client_config(mesh.endpoint), mission=mesh.mission, name="test/nemesis") as bus:
            robots = Robots(bus)
            starting = [mesh.start_agent("world", "--robots", str(len(ROBOTS))),
                        mesh.start_agent("map-aggregator", "--journal", str(journal), "--emax", str(EMAX)),
                        mesh.start_agent("worker", actor_id="w1")]
            await asyncio.gather(*(_line(d, ": running") for d in starting))
            # "running" is printed once the aggregator has declared its queryables; the router may tell this
            # session a moment later (it did not, once, on CI's clone): wait for the route, then ask.
            await wait_routed(bus, keys.MAP_SUMMARY, "queryable", timeout_s=scaled_s(STEP_S))
            await bus.ask(keys.MAP_SUMMARY, Ack(), expected=MapSummary, timeout_s=STEP_S)  # it serves: robots find it
            for rid in ROBOTS:
                await _line(mesh.start_agent("robot", "--period", "0.02", "--emax", str(EMAX), actor_id=rid),
                            f"robot {rid}: running")
            await robots.until(lambda: all(s.revenue > 0 for s in robots.latest.values()) and
                               len(robots.latest) == len(ROBOTS), what="both robots paid", mesh=mesh)

            for fault in order:
                await robots.advance("r1", int(rng.integers(10, 40)), mesh=mesh)
                await _nemesis(fault, mesh, robots, rng)

            # After the last fault the team gets on with it: the map grows.
            after_faults = await _summary(bus, robots, mesh)
            while (grown := await _summary(bus, robots, mesh)).accepted <= after_faults.accepted:
                await robots.advance("r1", 10, mesh=mesh)
            assert grown.revenue, grown

            for rid in ROBOTS:  # no robot was stopped by another's fault: each is running and stops cleanly
                daemon = mesh.daemons[rid]
                assert daemon.returncode is None, daemon.report()
                state = robots.latest[rid]
                assert "fail" not in state.stop_reason, state
                daemon.interrupt()
                assert daemon.wait_exit(timeout_s=15.0) == 0, daemon.report()
            final = await _summary(bus, robots, mesh)
            for name in ("w1", "map-aggregator", "world"):
                mesh.daemons[name].interrupt()
                assert mesh.daemons[name].wait_exit(timeout_s=15.0) == 0, mesh.daemons[name].report()
        tracebacks = [d.report() for d in [*mesh.restarted, *mesh.daemons.values()]
                      if any("Traceback" in line for line in d.lines())]
        assert not tracebacks, "\n".join(tracebacks)

    # The checker. Every decided submission is in the journal exactly once, by its identity.
    entries = list(Journal(journal).replay())
    identities = [(e.submission.rid, getattr(e.submission, "incarnation", None), e.submission.seq) for e in entries]
    assert len(identities) == len(set(identities)), "a submission was persisted twice"
    # Replaying the journal rebuilds exactly what the aggregator answered with: the same map and ledger.
    store = MapStore(MapGeometry(env_cells=ENV_CELLS), Economy(emax=EMAX))
    for entry in entries:
        store.submit(entry.submission, tick=entry.tick)
    assert store.map_sha256() == final.map_sha256
    assert store.counts["accepted"] == final.accepted
    assert store.revenue == pytest.approx(final.revenue)
    # Nothing paid twice: the ledger is the sum of the accepted receipts, and no robot believes
    # itself paid more than the ledger says (a resend counted twice would show here).
    receipts = [r for r in store.receipts.values() if r.status == "accepted"]
    for rid in ROBOTS:
        paid = sum(r.revenue for r in receipts if r.rid == rid)
        assert final.revenue.get(rid, 0.0) == pytest.approx(paid)
        assert robots.latest[rid].revenue <= paid + 1e-6, (rid, robots.latest[rid].revenue, paid)
