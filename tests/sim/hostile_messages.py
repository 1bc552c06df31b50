"""Hostile messages for tests/sim/test_hostile.py: what no honest robot sends.

Schema-valid ones (:func:`forged_query`: a payload naming another robot than its key;
:func:`unphysical_query`: values no robot on the floor could send), malformed payloads
(:func:`malformed_payload`) and hostile samples (:func:`hostile_sample`). Each is built
from a :class:`Pick` seeded by hypothesis (see :func:`batch`).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import msgpack
import numpy as np
from hypothesis import strategies as st

from agora.agents.runtime import keys
from agora.robot_core import rle
from agora.robot_core.cells import UNMAPPED, encode_cells
from agora.robot_core.local_map import MapGeometry
from agora.schemas import SCHEMA_VERSION, encode
from agora.schemas.coalition import LeaveRequest, ViewRequest
from agora.schemas.common import ClockDone, ClockTick, CommitRequest, PoseData
from agora.schemas.compute import ProfitRequest
from agora.schemas.mapping import (
    BlockedReport,
    LocalMapSubmission,
    MapAreaRequest,
    ScanRecord,
    SyncRequest,
    TargetStatsRequest,
)
from agora.schemas.robot import FootprintScan, LoopCloseReport, RobotState, TruePose
from agora.schemas.sim import CaptureRequest, MoveRequest, SpawnRequest
from tests.agents.test_arbiter import bid, proposal
from tests.schemas.test_codec import sample_message

ROBOTS = ["r1", "r2"]
STRANGERS = ["r9", "ghost"]
"""Robot ids no robot of the mission has: a hostile client may use them on their own keys."""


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
        return _index_off_the_grid(draw, rid)
    if kind == 8:  # areas outside the map, and robots the world does not have
        x0 = draw.int(0, 10**6)
        return draw.pick([
            (keys.MAP_AREA, MapAreaRequest(ix0=x0, iy0=0, ix1=x0, iy1=10)),
            (keys.MAP_AREA, MapAreaRequest(ix0=0, iy0=0, ix1=505 + x0, iy1=10)),
            (keys.world_request(rid, "spawn"), SpawnRequest(rid=rid)),
            (keys.world_request(rid, "capture"), CaptureRequest(rid=rid, tick=x0)),
            (keys.compute_profit("w1", rid), replace(sample_message(ProfitRequest), rid=rid, behaviour="TELEPORT")),
        ])
    # counters going backwards: a commit of a tick that is long past
    return draw.pick([keys.clock_commit("map-aggregator"), keys.clock_commit("world")]), \
        CommitRequest(tick=0)


def _index_off_the_grid(draw: Pick, rid: str) -> Query:
    """A submission, blocked report, sync or target-stats request for a local map outside the grid."""
    index = draw.pick([(-1, 2), (2, 16), (10**6, 0), (3, -(2**40))])
    target = draw.pick(["submit", "blocked", "sync", "targets"])
    if target == "submit":
        return keys.map_submit(rid), _submission(rid, index=index)
    if target == "blocked":
        return keys.map_blocked(rid), BlockedReport(rid=rid, index=index)
    if target == "sync":
        return keys.map_sync(rid), SyncRequest(rid=rid, index=index)
    return keys.MAP_TARGETS, TargetStatsRequest(index=index)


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
                  keys.world_request("r1", "capture"), keys.WORLD_TRUTH, keys.compute_profit("w1", "r1"),
                  keys.clock_commit("world"), keys.clock_commit("map-aggregator"),
                  keys.clock_commit("coalition-arbiter")]


KINDS = {"forged": forged_query, "unphysical": unphysical_query}
SEEDS = st.integers(0, 2**63 - 1)


def batch(*, valid: int, malformed: int, samples: int
          ) -> st.SearchStrategy[tuple[list[tuple[str, int]], list[int], list[int]]]:
    """One round of an attack: ``valid`` schema-valid hostile queries (kind and seed each), the seeds of
    ``malformed`` malformed queries and of ``samples`` hostile samples."""
    kinds = st.lists(st.tuples(st.sampled_from(sorted(KINDS)), SEEDS), min_size=valid, max_size=valid)
    return st.tuples(kinds, st.lists(SEEDS, min_size=malformed, max_size=malformed),
                     st.lists(SEEDS, min_size=samples, max_size=samples))


def build(drawn: tuple[list[tuple[str, int]], list[int], list[int]]) -> tuple[list[Query], list[tuple[str, bytes]]]:
    valid, malformed, samples = drawn
    queries = [KINDS[kind](Pick(seed)) for kind, seed in valid]
    for seed in malformed:
        pick = Pick(seed)
        queries.append((pick.pick(ALL_QUERYABLES), malformed_payload(pick)))
    return queries, [hostile_sample(Pick(seed)) for seed in samples]


