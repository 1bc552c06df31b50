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
from dataclasses import dataclass, replace
from typing import Any

import msgpack
import numpy as np
import pytest
import zenoh
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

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
from agora.robot_core import rle
from agora.robot_core.cells import UNMAPPED, encode_cells
from agora.robot_core.local_map import MapGeometry
from agora.robot_core.motion import default_robot_file, parse_robot_file
from agora.schemas import MAX_PAYLOAD_BYTES, SCHEMA_VERSION, decode, encode
from agora.schemas.coalition import LeaveRequest, ViewRequest
from agora.schemas.common import Ack, ClockDone, ClockTick, CommitRequest, ErrorReply, PoseData
from agora.schemas.compute import Economy, ProfitRequest
from agora.schemas.mapping import (
    BlockedReport,
    LocalMapSubmission,
    MapAreaRequest,
    MapSummary,
    ScanRecord,
    SyncRequest,
    TargetStatsRequest,
    TeamRequest,
    TeamState,
)
from agora.schemas.robot import FootprintScan, LoopCloseReport, RobotState, TruePose
from agora.schemas.sim import CaptureRequest, MoveRequest, SpawnRequest
from agora.sim.conductor import Conductor
from agora.sim.floors import floor_from_spec
from agora.sim.world import WorldActor, WorldState
from tests.agents.test_arbiter import bid, proposal
from tests.conftest import free_loopback_port
from tests.schemas.test_codec import sample_message

pytestmark = pytest.mark.slow

ROBOTS = ["r1", "r2"]
STRANGERS = ["r9", "ghost"]
"""Robot ids no robot of the mission has: a hostile client may use them on their own keys."""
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


# ---------------------------------------------------------------- hostile messages

Query = tuple[str, Any]
"""A key suffix and a message (or raw bytes) to ask it."""


class Pick:
    """Draws for one hostile message, from a seed hypothesis chose (hypothesis draws the kind and the seed of
    each message; drawing every field through hypothesis would cost more than the mission under test)."""

    def __init__(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)

    def pick(self, options: list[Any] | tuple[Any, ...]) -> Any:
        return options[int(self.rng.integers(len(options)))]

    def int(self, lo: int, hi: int) -> int:
        """An integer in [lo, hi], the ends drawn often (where counters break)."""
        if self.rng.random() < 0.25:
            return self.pick([lo, hi])
        return lo + int(self.rng.integers(0, 2**62)) % (hi - lo + 1)

    def float(self, lo: float, hi: float) -> float:
        return float(np.exp(self.rng.uniform(np.log(lo), np.log(hi)))) if lo > 0 else float(self.rng.uniform(lo, hi))

    def bool(self) -> bool:
        return bool(self.rng.integers(2))

    def bytes(self, max_size: int) -> bytes:
        return self.rng.bytes(int(self.rng.integers(0, max_size + 1)))

    def forged_pair(self) -> tuple[str, str]:
        """(the robot the payload names, the robot whose key it travels on): never the same."""
        named, owner = self.rng.choice(ROBOTS + STRANGERS, size=2, replace=False)
        return str(named), str(owner)

    def off_floor(self) -> float:
        return self.pick([1e308, -1e308, 1e12, -40.0, self.float(30.0, 1e300)])


def _state(rid: str, **changes: Any) -> RobotState:
    fields: dict[str, Any] = dict(rid=rid, tick=1, pose=PoseData(x_m=2.0, y_m=2.0, theta_rad=0.0),
                                  cov_xy_m2=np.diag([1e-4, 1e-4]), error_cells2=1.0, behaviour="AVAILABLE")
    fields.update(changes)
    return RobotState(**fields)


def _submission(rid: str, *, index: tuple[int, int] = (5, 5), cells: np.ndarray | None = None,
                scans: list[ScanRecord] | None = None, seq: int = 0) -> LocalMapSubmission:
    if cells is None:
        cells = np.full((84, 84), UNMAPPED, dtype=np.uint8)
    return LocalMapSubmission(rid=rid, seq=seq, index=index, cells_rle=rle.compress(cells),
                              scans=scans or [], incarnation=99)


def forged_query(draw: Pick) -> Query:
    """A message that would pass on its own key, sent on another robot's."""
    named, owner = draw.forged_pair()
    kind = draw.pick(["submit", "sync", "blocked", "report", "propose", "bid", "leave", "view",
                                 "spawn", "move", "capture"])
    if kind == "submit":
        return keys.map_submit(owner), _submission(named, seq=draw.int(0, 2**40))
    if kind == "sync":
        return keys.map_sync(owner), SyncRequest(rid=named, index=(draw.int(0, 15), 3))
    if kind == "blocked":
        return keys.map_blocked(owner), BlockedReport(rid=named, index=(2, draw.int(0, 15)))
    if kind == "report":
        return keys.team_report(owner), _state(named, tick=draw.int(0, 2**62))
    if kind == "propose":
        return keys.coalition_request(owner, "propose"), proposal(named, draw.int(1, 99), expiry=10**6)
    if kind == "bid":
        return keys.coalition_request(owner, "bid"), bid(named, "r1:1", draw.int(1, 99))
    if kind == "leave":
        return keys.coalition_request(owner, "leave"), LeaveRequest(rid=named, seq=1, coalition_id="r1:1")
    if kind == "view":
        return keys.coalition_request(owner, "view"), ViewRequest(rid=named, considering=draw.bool())
    if kind == "spawn":
        return keys.world_request(owner, "spawn"), SpawnRequest(rid=named)
    if kind == "move":
        return keys.world_request(owner, "move"), MoveRequest(rid=named, tick=draw.int(0, 2**62),
                                                              kind="forward", direction=0, burst_us=1000)
    return keys.world_request(owner, "capture"), CaptureRequest(rid=named, tick=draw.int(0, 2**62))


def unphysical_query(draw: Pick) -> Query:
    """On the sender's own key, values no robot on this floor could send."""
    rid = draw.pick(STRANGERS)
    kind = draw.int(0, 9)
    if kind == 0:  # the ghost robot of the issue, or anywhere else off the floor
        return keys.team_report(rid), _state(rid, pose=PoseData(x_m=draw.off_floor(), y_m=2.0, theta_rad=0.0))
    if kind == 1:
        return keys.team_report(rid), _state(rid, target=(2.0, draw.off_floor()))
    if kind == 2:  # not symmetric, or negative definite, or absurdly large
        a = draw.float(1e-6, 1.0)
        cov = draw.pick([np.array([[a, a], [0.0, a]]), np.array([[a, 2 * a], [2 * a, a]]),
                                    np.diag([-a, a]), np.diag([1e9, a])])
        return keys.team_report(rid), _state(rid, cov_xy_m2=cov)
    if kind == 3:  # an all-occupied, error-free local map with no scans (issue 26, point 2)
        cells = np.full((84, 84), encode_cells(True, 0.0, error_scale=20.0), dtype=np.uint8)
        return keys.map_submit(rid), _submission(rid, cells=cells, index=(draw.int(0, 15), 4))
    if kind == 4:  # cells far from every scan that claims to have drawn them
        cells = np.full((84, 84), UNMAPPED, dtype=np.uint8)
        cells[70:, 70:] = encode_cells(False, 1.0, error_scale=20.0)
        ox, oy = MapGeometry(env_cells=504).origin_cells((5, 5))
        scan = ScanRecord(scan_id=7, pose=PoseData(x_m=(ox + 2) * 0.02, y_m=(oy + 2) * 0.02, theta_rad=0.0),
                          error_cells2=1.0)
        return keys.map_submit(rid), _submission(rid, cells=cells, scans=[scan])
    if kind == 5:  # cells with less error than the scan that saw them
        cells = np.full((84, 84), UNMAPPED, dtype=np.uint8)
        cells[40:44, 40:44] = encode_cells(False, 0.0, error_scale=20.0)
        ox, oy = MapGeometry(env_cells=504).origin_cells((5, 5))
        scan = ScanRecord(scan_id=8, pose=PoseData(x_m=(ox + 42) * 0.02, y_m=(oy + 42) * 0.02, theta_rad=0.0),
                          error_cells2=draw.float(5.0, 19.0))
        return keys.map_submit(rid), _submission(rid, cells=cells, scans=[scan])
    if kind == 6:  # scans off the floor
        scan = ScanRecord(scan_id=9, pose=PoseData(x_m=draw.off_floor(), y_m=1.0, theta_rad=0.0), error_cells2=1.0)
        return keys.map_submit(rid), _submission(rid, scans=[scan])
    if kind == 7:  # local-map indices outside the grid
        index = draw.pick([(-1, 2), (2, 16), (10**6, 0), (3, -(2**40))])
        target = draw.pick(["submit", "blocked", "sync", "targets"])
        if target == "submit":
            return keys.map_submit(rid), _submission(rid, index=index)
        if target == "blocked":
            return keys.map_blocked(rid), BlockedReport(rid=rid, index=index)
        if target == "sync":
            return keys.map_sync(rid), SyncRequest(rid=rid, index=index)
        return keys.MAP_TARGETS, TargetStatsRequest(index=index)
    if kind == 8:  # areas outside the map, and robots the world does not have
        x0 = draw.int(0, 10**6)
        return draw.pick([
            (keys.MAP_AREA, MapAreaRequest(ix0=x0, iy0=0, ix1=x0, iy1=10)),
            (keys.MAP_AREA, MapAreaRequest(ix0=0, iy0=0, ix1=505 + x0, iy1=10)),
            (keys.world_request(rid, "spawn"), SpawnRequest(rid=rid)),
            (keys.world_request(rid, "capture"), CaptureRequest(rid=rid, tick=x0)),
            (keys.compute_profit("w1"), replace(sample_message(ProfitRequest), behaviour="TELEPORT")),
        ])
    # counters going backwards: a commit of a tick that is long past
    return draw.pick([keys.clock_commit("map-aggregator"), keys.clock_commit("world")]), \
        CommitRequest(tick=0)


def _wire(name: str, data: dict[str, Any], *, version: int = SCHEMA_VERSION) -> bytes:
    return msgpack.packb({"v": version, "t": name, "d": data}, use_bin_type=True)


def _bad_ndarray(header: list[Any], body: bytes) -> msgpack.ExtType:
    return msgpack.ExtType(1, msgpack.packb(header) + body)


def malformed_payload(draw: Pick) -> bytes:
    kind = draw.int(0, 7)
    valid = encode(_state("r9"))
    if kind == 0:
        return draw.bytes(120)
    if kind == 1:
        return valid[:draw.int(0, len(valid) - 1)]
    if kind == 2:
        return _wire("Ack", {"detail": ""}, version=draw.pick([0, 2, -1, "1", None]))
    if kind == 3:  # NaN and infinity where a number must be finite
        nan = draw.pick([float("nan"), float("inf"), -float("inf")])
        return _wire("SyncRequest", {"rid": "r9", "index": [nan, 1]}) if draw.bool() else \
            _wire("TargetStatsRequest", {"index": [1, nan]})
    if kind == 4:  # integers beyond int64 (msgpack carries up to uint64)
        return _wire("CommitRequest", {"tick": draw.int(2**63, 2**64 - 1)})
    if kind == 5:  # ndarray headers that lie
        ext = draw.pick([_bad_ndarray(["<f8", [2, 2]], b"\x00" * 8), _bad_ndarray(["|O", [1]], b"x"),
                                    _bad_ndarray(["<f8", [-1, 2]], b""), msgpack.ExtType(1, b"\xc1\x00"),
                                    _bad_ndarray(["not a dtype", [2]], b"ab")])
        return msgpack.packb({"v": SCHEMA_VERSION, "t": "MapPatch", "d": {"ix0": 0, "iy0": 0, "cells": ext}},
                             use_bin_type=True)
    if kind == 6:
        return _wire(draw.pick(["NoSuchMessage", "", "ErrorReply"]), {"x": 1})
    return _wire("Ack", {"detail": "", "extra": draw.int(-(2**63), 2**64 - 1)})


SAMPLE_KEYS = ["robots/{rid}/state", "robots/{rid}/truth", "robots/{rid}/sensors/footprint",
               "robots/{rid}/loop_close", "clock/done/{rid}", "clock/tick", "coalitions/events", "team/events",
               "metrics"]


def hostile_sample(draw: Pick) -> tuple[str, bytes]:
    """A sample on a subscribed key: forged (another robot's key), out of order, or malformed."""
    named, owner = draw.forged_pair()
    kind = draw.int(0, 6)
    if kind == 0:
        return keys.robot_state(owner), encode(_state(named))
    if kind == 1:
        return keys.robot_truth(owner), encode(TruePose(rid=named, tick=1, pose=PoseData(x_m=1, y_m=1, theta_rad=0)))
    if kind == 2:
        scan = FootprintScan(rid=named, tick=1, scan_id=1, points_robot_m=np.zeros((3, 2), dtype="<f4"),
                             occupied=np.zeros(3, dtype=bool))
        return keys.robot_sensor(owner, "footprint"), encode(scan)
    if kind == 3:
        report = LoopCloseReport(rid=named, tick=1, supervisor=owner, error_before_cells2=1.0,
                                 error_after_cells2=0.5, scans=1, maps=1)
        return keys.robot_loop_close(owner), encode(report)
    if kind == 4:
        return keys.clock_done(owner), encode(ClockDone(actor=named, tick=draw.int(0, 2**62)))
    if kind == 5:  # a tick from the past, or far ahead: robots step only on the next one
        return keys.CLOCK_TICK, encode(ClockTick(tick=draw.pick([0, 1, 10**9, 2**62])))
    return draw.pick(SAMPLE_KEYS).format(rid=owner), malformed_payload(draw)


ALL_QUERYABLES = [keys.map_submit("r1"), keys.map_sync("r1"), keys.map_blocked("r1"), keys.team_report("r1"),
                  keys.MAP_AREA, keys.MAP_TARGETS, keys.MAP_WIDE_AREA, keys.MAP_SUMMARY, keys.TEAM,
                  keys.coalition_request("r1", "propose"), keys.coalition_request("r1", "bid"),
                  keys.coalition_request("r1", "leave"), keys.coalition_request("r1", "view"),
                  keys.COALITION_SUMMARY, keys.world_request("r1", "spawn"), keys.world_request("r1", "move"),
                  keys.world_request("r1", "capture"), keys.WORLD_TRUTH, keys.compute_profit("w1"),
                  keys.clock_commit("world"), keys.clock_commit("map-aggregator"),
                  keys.clock_commit("coalition-arbiter")]


KINDS = {"forged": forged_query, "unphysical": unphysical_query}
SEEDS = st.integers(0, 2**63 - 1)


def batch() -> st.SearchStrategy[tuple[list[tuple[str, int]], list[int], list[int]]]:
    """One round of the attack: BATCH schema-valid hostile queries (kind and seed each), the seeds of
    MALFORMED malformed queries and of SAMPLES hostile samples."""
    valid = st.lists(st.tuples(st.sampled_from(sorted(KINDS)), SEEDS), min_size=BATCH, max_size=BATCH)
    return st.tuples(valid, st.lists(SEEDS, min_size=MALFORMED, max_size=MALFORMED),
                     st.lists(SEEDS, min_size=SAMPLES, max_size=SAMPLES))


def build(drawn: tuple[list[tuple[str, int]], list[int], list[int]]) -> tuple[list[Query], list[tuple[str, bytes]]]:
    valid, malformed, samples = drawn
    queries = [KINDS[kind](Pick(seed)) for kind, seed in valid]
    for seed in malformed:
        pick = Pick(seed)
        queries.append((pick.pick(ALL_QUERYABLES), malformed_payload(pick)))
    return queries, [hostile_sample(Pick(seed)) for seed in samples]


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
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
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
        @given(batch())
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
