"""No peer can stop, impersonate or poison the team (issue 26, points 1, 3 and 4).

A lockstep mission runs for real on one loopback router, every actor in this
process: world, map aggregator, coalition arbiter, a worker, a recorder, two
robots and a conductor whose ticks the test drives. Between ticks, a hostile
client sends hypothesis-generated messages to every queryable and every
subscription: payloads that pass the schema but name another robot than their
key, poses off the floor or at 1e308, covariances that are not PSD, counters
beyond int64 or going backwards, local-map indices outside the grid, cells no
scan of the submission saw; and malformed ones (random bytes, truncated
msgpack, another schema version, NaN, oversized, bad ndarray headers). The
test asserts what an operator would notice: no actor stopped, every hostile
query got a typed ErrorReply, the map hash did not move, and the robots kept
exploring afterwards.
"""

from __future__ import annotations

import asyncio
import os
import threading
import time
from collections import Counter
from concurrent.futures import Future
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest
import zenoh
from hypothesis import HealthCheck, Phase, given, settings

from agora.agents.runtime.ports import free_loopback_endpoint
from agora.agents.aggregator.actor import MapAggregator
from agora.agents.aggregator.store import MapStore
from agora.agents.arbiter.actor import CoalitionArbiter
from agora.agents.recorder import Recorder
from agora.agents.recording import RecordingTarget, open_recording
from agora.agents.robot import RobotActor, RobotConfig
from agora.agents.runtime import keys
from agora.agents.runtime.actor import Actor
from agora.agents.runtime.bus import Bus
from agora.agents.runtime.zenoh_config import client_config, router_config
from agora.agents.worker import Worker
from agora.drivers.sim_driver import SimDriver
from agora.robot_core.local_map import MapGeometry
from agora.robot_core.motion import default_robot_file, parse_robot_file
from agora.schemas import MAX_PAYLOAD_BYTES, decode, encode
from agora.schemas.common import Ack, ErrorReply, PoseData
from agora.schemas.compute import Economy
from agora.schemas.mapping import MapSummary, TeamRequest, TeamState
from agora.sim.conductor import Conductor
from agora.sim.floors import floor_from_spec
from agora.sim.world import WorldActor, WorldState
from tests.sim.hostile_messages import ROBOTS, STRANGERS, Query, _state, batch, build

pytestmark = pytest.mark.slow

EXAMPLES = int(os.environ.get("AGORA_HOSTILE_EXAMPLES", "25"))
BATCH, MALFORMED, SAMPLES = 400, 40, 60
"""EXAMPLES x BATCH >= 10^4 schema-valid hostile queries, besides the malformed ones and the samples."""
TICKS_BEFORE, TICKS_AFTER = 6, 6
ASK_S = 10.0


# ---------------------------------------------------------------- the mission


class SteppedConductor(Conductor):
    """The real conductor (its clock/done subscription, its barrier), ticked by the test."""

    async def _conduct(self) -> None:
        await self.wait_for_robots()
        self.ready.set()
        await self._stopping.wait()

    async def on_start(self) -> None:
        self.ready = asyncio.Event()
        await super().on_start()


@dataclass
class Mission:
    loop: asyncio.AbstractEventLoop
    actors: list[Actor]
    robots: list[RobotActor]
    aggregator: MapAggregator
    conductor: SteppedConductor
    hostile: Bus
    geometry: MapGeometry
    tick: int = 0

    def run(self, coro: Any, timeout_s: float = 120.0) -> Any:
        future: Future[Any] = asyncio.run_coroutine_threadsafe(coro, self.loop)
        return future.result(timeout_s)


async def _start(endpoint: str, mission: str) -> Mission:
    def bus(name: str) -> Bus:
        return Bus.open(client_config(endpoint), mission=mission, name=name)

    floor = floor_from_spec("office", np.random.default_rng(7))
    robot_toml = default_robot_file().read_text(encoding="utf-8")
    state = WorldState.create(floor, parse_robot_file(robot_toml), ROBOTS, seed=7, sensor="ideal")
    geometry = MapGeometry(env_cells=floor.size_cells, cell_m=floor.cell_m)
    economy = Economy(emax=20.0)
    aggregator = MapAggregator(bus("map-aggregator"), MapStore(geometry, economy), lockstep=True)
    arbiter = CoalitionArbiter(bus("coalition-arbiter"), economy=economy, lockstep=True, cell_m=floor.cell_m)
    recording = open_recording(RecordingTarget(), recording_id=f"{mission}-hostile")
    services: list[Actor] = [WorldActor(bus("world"), state, lockstep=True), aggregator, arbiter,
                             Worker(bus("worker/w1"), "w1"),
                             Recorder(bus("recorder"), recording, env_cells=floor.size_cells, cell_m=floor.cell_m,
                                      map_every=0)]
    for actor in services:
        asyncio.get_running_loop().create_task(actor.run())
        await asyncio.wait_for(actor.started.wait(), 30)
    robots = []
    for number, rid in enumerate(ROBOTS, start=1):
        b = bus(rid)
        robots.append(RobotActor(b, SimDriver(b, rid), RobotConfig(rid=rid, robot_toml=robot_toml, economy=economy,
                                                                    incarnation=number)))
    for robot in robots:
        asyncio.get_running_loop().create_task(robot.run())
        await asyncio.wait_for(robot.started.wait(), 30)
    conductor = SteppedConductor(bus("conductor"), robots=ROBOTS, steps=0,
                                 committers=["world", "map-aggregator", "coalition-arbiter"], error_scale=20.0,
                                 env_cells=floor.size_cells)
    asyncio.get_running_loop().create_task(conductor.run())
    await asyncio.wait_for(conductor.started.wait(), 30)
    await asyncio.wait_for(conductor.ready.wait(), 30)
    return Mission(loop=asyncio.get_running_loop(), actors=[*services, *robots, conductor], robots=robots,
                   aggregator=aggregator, conductor=conductor, hostile=bus("hostile"), geometry=geometry)


async def _ticks(m: Mission, n: int) -> None:
    for _ in range(n):
        m.tick += 1
        await m.conductor._run_tick(m.tick)


async def _summary(m: Mission) -> MapSummary:
    return await m.hostile.ask(keys.MAP_SUMMARY, Ack(), expected=MapSummary, timeout_s=ASK_S)


async def _team(m: Mission) -> TeamState:
    return await m.hostile.ask(keys.TEAM, TeamRequest(), expected=TeamState, timeout_s=ASK_S)


# ---------------------------------------------------------------- sending


async def _ask_raw(bus: Bus, suffix: str, payload: bytes) -> Any:
    """A query with exactly these bytes; the first reply decoded (an ErrorReply for a refusal)."""
    future: asyncio.Future[tuple[bool, bytes]] = bus.loop.create_future()

    def on_reply(reply: zenoh.Reply) -> None:
        ok = reply.ok is not None
        data = (reply.ok if ok else reply.err).payload.to_bytes()
        bus.loop.call_soon_threadsafe(lambda: future.done() or future.set_result((ok, data)))

    bus.session.get(bus.key(suffix), zenoh.handlers.Callback(on_reply, None, indirect=False), payload=payload,
                    timeout=ASK_S)
    ok, data = await asyncio.wait_for(future, ASK_S + 1)
    return decode(data) if ok else decode(data, ErrorReply)


async def _hammer(m: Mission, queries: list[Query], samples: list[tuple[str, bytes]], codes: Counter[str],
                  accepted: list[str]) -> None:
    async def one(suffix: str, msg: Any) -> None:
        reply = await _ask_raw(m.hostile, suffix, msg if isinstance(msg, bytes) else encode(msg))
        if isinstance(reply, ErrorReply):
            codes[reply.code] += 1
        else:
            accepted.append(f"{suffix}: {type(msg).__name__} got {type(reply).__name__}")

    for suffix, payload in samples:
        m.hostile.session.put(m.hostile.key(suffix), payload)
    for start in range(0, len(queries), 200):
        await asyncio.gather(*(one(s, q) for s, q in queries[start:start + 200]))


# ---------------------------------------------------------------- the test


@pytest.mark.timeout(240)
def test_hostile_messages_stop_no_actor_change_no_map_and_every_query_gets_a_typed_error(tmp_path):
    endpoint = free_loopback_endpoint()
    conf = router_config(endpoint)
    conf.insert_json5("scouting/delay", "0")
    router = zenoh.open(conf)
    loop = asyncio.new_event_loop()
    thread = threading.Thread(target=loop.run_forever, daemon=True)
    thread.start()
    m: Mission | None = None
    try:
        m = asyncio.run_coroutine_threadsafe(_start(endpoint, "hostile"), loop).result(120)
        m.run(_ticks(m, TICKS_BEFORE))
        before = m.run(_summary(m))
        moves_before = {s.rid: s.moves for s in m.run(_team(m)).robots}
        assert before.accepted > 0, "the robots mapped something before the attack"
        codes: Counter[str] = Counter()
        accepted: list[str] = []
        sent = Counter()
        trace = [time.perf_counter()]

        # Generation only: a failure here is a message that broke the mission, worth seeing as sent.
        @settings(max_examples=EXAMPLES, deadline=None, database=None, derandomize=True,
                  suppress_health_check=list(HealthCheck), phases=[Phase.generate])
        @given(batch(valid=BATCH, malformed=MALFORMED, samples=SAMPLES))
        def attack(drawn: tuple[list[tuple[str, int]], list[int], list[int]]) -> None:
            queries, samples = build(drawn)
            sent["queries"] += len(queries)
            sent["malformed"] += sum(isinstance(q, bytes) for _, q in queries)
            sent["samples"] += len(samples)
            started = time.perf_counter()
            m.run(_hammer(m, queries, samples, codes, accepted))
            if os.environ.get("AGORA_HOSTILE_TRACE"):
                print(f"batch of {len(queries)} queries: {time.perf_counter() - started:.2f} s "
                      f"(generated in {started - trace[-1]:.2f} s)", flush=True)
            trace.append(time.perf_counter())

        attack()
        # A few oversized payloads: refused before they are parsed.
        huge = b"\x00" * (MAX_PAYLOAD_BYTES + 1)
        for suffix in (keys.map_submit("r9"), keys.MAP_AREA, keys.team_report("r9")):
            reply = m.run(_ask_raw(m.hostile, suffix, huge))
            assert isinstance(reply, ErrorReply) and reply.code == "malformed"
        after = m.run(_summary(m))
        stopped = [f"{a.kind}/{a.id}" for a in m.actors if a.stopping]

        assert sent["queries"] - sent["malformed"] >= 10_000
        assert not accepted, f"hostile queries that were answered as valid: {accepted[:5]}"
        assert sum(codes.values()) == sent["queries"], "every hostile query got a typed ErrorReply"
        assert codes["forged"] > 1000 and codes["unphysical"] > 500 and codes["malformed"] > 500, codes
        assert not stopped, f"actors stopped: {stopped}"
        assert after.map_sha256 == before.map_sha256, "refused input changed the map"
        assert (after.accepted, after.submissions) == (before.accepted, before.submissions)
        assert m.aggregator.staged_submissions == [] and not m.aggregator.staged_states
        assert not any(rid in m.aggregator.team for rid in STRANGERS), "no ghost in the team table"
        assert m.aggregator.bus.forged > 0 and after.refusals["forged"] > 0
        recorder = next(a for a in m.actors if isinstance(a, Recorder))
        assert recorder.bus.forged > 0 and m.conductor.bus.forged > 0, "forged samples dropped and counted"

        # The mission goes on: the robots keep exploring and trading after the attack.
        m.run(_ticks(m, TICKS_AFTER))
        team = m.run(_team(m))
        assert not [a for a in m.actors if a.stopping]
        assert all(r.step_failures == Counter() for r in m.robots), [r.step_failures for r in m.robots]
        assert {s.rid for s in team.robots} == set(ROBOTS)
        assert all(s.moves > moves_before[s.rid] for s in team.robots), "the robots kept exploring"
        assert all(s.tick == m.tick for s in team.robots), "every robot stepped on every tick"
    finally:
        if m is not None:
            async def stop() -> None:
                for actor in reversed(m.actors):
                    actor.stop()
                await asyncio.gather(*(a.wait_stopped() for a in m.actors))
                m.hostile.close()
            m.run(stop())
        loop.call_soon_threadsafe(loop.stop)
        thread.join(10)
        loop.close()
        router.close()


@pytest.mark.timeout(120)
async def test_robots_keep_exploring_whatever_the_team_table_holds(zenoh_router: str) -> None:
    """The issue's ghost robot at x = 1e308, already in the team table (put there by hand, as an aggregator
    that checked nothing would have): no robot step fails on it, and every robot keeps moving."""
    m = await _start(zenoh_router, "ghost")
    try:
        ghost = _state("ghost", pose=PoseData(x_m=1e308, y_m=2.0, theta_rad=0.0))
        m.aggregator.team["ghost"] = ghost  # before the first tick, when every robot plans its first move
        await _ticks(m, 2)
        moves = {s.rid: s.moves for s in (await _team(m)).robots if s.rid in ROBOTS}
        await _ticks(m, 10)
        team = await _team(m)
        assert "ghost" in {s.rid for s in team.robots}, "the robots were handed the ghost every tick"
        assert all(r.step_failures == Counter() for r in m.robots), [r.step_failures for r in m.robots]
        assert all(s.moves > moves[s.rid] for s in team.robots if s.rid in ROBOTS)
        assert not [a for a in m.actors if a.stopping]
    finally:
        for actor in reversed(m.actors):
            actor.stop()
        await asyncio.gather(*(a.wait_stopped() for a in m.actors))
        m.hostile.close()
