"""Identity from keys, physical values, runs told apart (issue 26, points 1, 3 and 5), piece by piece.

The whole-mission attack is tests/sim/test_hostile.py; here each rule is shown on its own: which
robot a key carries, the one forged check the bus applies, the codec's generic checks, the
aggregator's floor checks, and submissions of two runs of one robot.
"""

from __future__ import annotations

import asyncio

import msgpack
import numpy as np
import pytest

from agora.agents.aggregator import physics
from agora.agents.aggregator.actor import MapAggregator
from agora.agents.aggregator.store import MapStore
from agora.agents.runtime import identity, keys
from agora.agents.runtime.bus import RemoteError
from agora.robot_core import rle
from agora.robot_core.cells import UNMAPPED, encode_cells
from agora.robot_core.local_map import MapGeometry
from agora.schemas import SchemaError, decode, encode
from agora.schemas.common import Ack, PoseData
from agora.schemas.compute import Economy
from agora.schemas.mapping import LocalMapSubmission, MapSummary, ScanRecord, SubmissionReceipt, TeamState
from agora.schemas.robot import RobotState

pytestmark = pytest.mark.timeout(30)
GEOMETRY = MapGeometry(env_cells=168)
ECONOMY = Economy(emax=40.0)


def state(rid: str = "r1", **changes) -> RobotState:
    fields = dict(rid=rid, tick=3, pose=PoseData(x_m=1.0, y_m=1.0, theta_rad=0.0), cov_xy_m2=np.diag([1e-4, 2e-4]),
                  error_cells2=1.0, behaviour="AVAILABLE")
    fields.update(changes)
    return RobotState(**fields)


def submission(*, rid: str = "r1", seq: int = 0, incarnation: int = 7, scans: list[ScanRecord] | None = None,
               error: float = 2.0) -> LocalMapSubmission:
    """A patch of free ground around (1.0, 1.0) m in local map (1, 1), seen from there."""
    cells = np.full((84, 84), UNMAPPED, dtype=np.uint8)
    cells[10:30, 10:30] = encode_cells(False, error, error_scale=ECONOMY.emax)  # global cells 38..58: 0.76-1.16 m
    if scans is None:
        scans = [ScanRecord(scan_id=seq, pose=PoseData(x_m=0.95, y_m=0.95, theta_rad=0.0), error_cells2=error)]
    return LocalMapSubmission(rid=rid, seq=seq, index=(1, 1), cells_rle=rle.compress(cells), scans=scans,
                              incarnation=incarnation)


# ---------------------------------------------------------------- identity from keys


@pytest.mark.parametrize(("key", "rid"), [
    (keys.robot_state("r3"), "r3"), (keys.robot_sensor("r3", "footprint"), "r3"), (keys.robot_loop_close("r3"), "r3"),
    (keys.map_submit("r3"), "r3"), (keys.map_sync("r3"), "r3"), (keys.map_blocked("r3"), "r3"),
    (keys.team_report("r3"), "r3"), (keys.coalition_request("r3", "bid"), "r3"),
    (keys.world_request("r3", "move"), "r3"), (keys.clock_done("r3"), "r3"),
    (keys.MAP_AREA, ""), (keys.TEAM, ""), (keys.WORLD_TRUTH, ""), (keys.COALITION_SUMMARY, ""),
    (keys.compute_profit("w1"), ""), (keys.CLOCK_TICK, ""),
])
def test_every_robot_originated_key_carries_its_robot_and_service_keys_carry_none(key: str, rid: str) -> None:
    assert keys.sender(key) == rid


def test_a_payload_naming_another_robot_than_its_key_is_forged_naming_the_field() -> None:
    assert identity.forged(keys.team_report("r1"), state("r1"), "rid") is None
    refusal = identity.forged(keys.team_report("r2"), state("r1"), "rid")
    assert refusal is not None and (refusal.code, refusal.field) == ("forged", "rid")
    # A robot's message on a key that names no robot is forged too.
    assert identity.forged(keys.TEAM, state("r1"), "rid").code == "forged"


async def test_the_bus_refuses_forged_queries_and_drops_forged_samples(open_bus, wait_routed) -> None:
    server, client = open_bus("server"), open_bus("client")
    heard: list[str] = []
    sampled = asyncio.Event()

    def on_sample(_key: str, msg: RobotState) -> None:
        heard.append(f"sample {msg.rid}")
        sampled.set()

    async def serve(_key: str, msg: RobotState) -> Ack:
        heard.append(f"query {msg.rid}")
        return Ack()

    server.queryable(keys.team_report("*"), serve, expected=RobotState, sender="rid")
    server.subscribe(keys.ALL_ROBOT_STATES, on_sample, expected=RobotState, sender="rid")
    await wait_routed(client, keys.team_report("r1"), "queryable")
    await wait_routed(client, keys.robot_state("r1"), "subscriber")

    with pytest.raises(RemoteError) as info:
        await client.ask(keys.team_report("r2"), state("r1"), expected=Ack, timeout_s=5)
    assert (info.value.error.code, info.value.error.field) == ("forged", "rid")
    client.publish(keys.robot_state("r2"), state("r1"))  # dropped
    client.publish(keys.robot_state("r1"), state("r1"))  # heard; samples from one publisher arrive in order
    assert await client.ask(keys.team_report("r1"), state("r1"), expected=Ack, timeout_s=5) == Ack()
    await asyncio.wait_for(sampled.wait(), 5)
    assert heard.count("query r1") == 1 and heard.count("sample r1") == 1
    assert server.forged == 2


# ---------------------------------------------------------------- generic checks in the codec


def _tamper(msg: object, **wire: object) -> bytes:
    envelope = msgpack.unpackb(encode(msg), raw=False, strict_map_key=False)
    envelope["d"].update(wire)
    return msgpack.packb(envelope, use_bin_type=True)


@pytest.mark.parametrize(("cov", "what"), [
    ([[1e-4, 1e-5], [0.0, 1e-4]], "not symmetric"),
    ([[-1e-4, 0.0], [0.0, 1e-4]], "negative variance"),
    ([[1e-4, 2e-4], [2e-4, 1e-4]], "negative determinant"),
    ([[1e9, 0.0], [0.0, 1.0]], "above"),
])
def test_covariances_that_are_not_symmetric_psd_or_are_absurd_are_refused_naming_the_field(cov, what) -> None:
    with pytest.raises(SchemaError, match=what) as info:
        decode(encode(state(cov_xy_m2=np.array(cov))), RobotState)
    assert info.value.field == "cov_xy_m2"


def test_rounding_asymmetry_of_a_dead_reckoned_covariance_passes() -> None:
    cov = np.array([[1e-4, 3e-5 * (1 + 1e-13)], [3e-5, 2e-4]])
    assert decode(encode(state(cov_xy_m2=cov)), RobotState).cov_xy_m2.tolist() == cov.tolist()


def test_integers_beyond_int64_are_refused_naming_the_field() -> None:
    with pytest.raises(SchemaError, match="int64") as info:
        decode(_tamper(state(), tick=2**63), RobotState)
    assert info.value.field == "tick"
    assert decode(_tamper(state(), tick=2**63 - 1), RobotState).tick == 2**63 - 1


# ---------------------------------------------------------------- floor checks at the aggregator


def test_a_ghost_robot_off_the_floor_is_unphysical() -> None:
    assert physics.state_problem(state(), GEOMETRY) is None
    assert physics.state_problem(state(pose=PoseData(x_m=1e308, y_m=1.0, theta_rad=0.0)), GEOMETRY).field == "pose"
    assert physics.state_problem(state(target=(1.0, -9.0)), GEOMETRY).field == "target"
    assert physics.state_problem(state(plan_m=[(1.0, 1.0), (99.0, 1.0)]), GEOMETRY).field == "plan_m[1]"


def test_cells_its_own_scans_do_not_support_are_unphysical() -> None:
    store = MapStore(GEOMETRY, ECONOMY)
    assert store.physical_problem(submission()) is None
    assert store.physical_problem(submission(scans=[])).field == "scans"
    far = [ScanRecord(scan_id=1, pose=PoseData(x_m=3.0, y_m=3.0, theta_rad=0.0), error_cells2=2.0)]
    assert "farther" in store.physical_problem(submission(scans=far)).message
    worse = [ScanRecord(scan_id=1, pose=PoseData(x_m=0.95, y_m=0.95, theta_rad=0.0), error_cells2=9.0)]
    assert "smaller error" in store.physical_problem(submission(scans=worse)).message
    off = [ScanRecord(scan_id=1, pose=PoseData(x_m=-5.0, y_m=0.95, theta_rad=0.0), error_cells2=2.0)]
    assert store.physical_problem(submission(scans=off)).field == "scans[0].pose"


async def test_the_aggregator_refuses_unphysical_and_backwards_input_and_changes_nothing(open_bus, wait_routed):
    aggregator = MapAggregator(open_bus("map-aggregator"), MapStore(GEOMETRY, ECONOMY), lockstep=False)
    task = asyncio.get_running_loop().create_task(aggregator.run())
    robot = open_bus("r1")
    try:
        await asyncio.wait_for(aggregator.started.wait(), 10)
        await wait_routed(robot, keys.map_submit("r1"), "queryable")
        empty = await robot.ask(keys.MAP_SUMMARY, Ack(), expected=MapSummary, timeout_s=5)
        cases = [
            (keys.team_report("r1"), state(pose=PoseData(x_m=1e308, y_m=1.0, theta_rad=0.0)), "unphysical", "pose"),
            (keys.map_submit("r1"), submission(scans=[]), "unphysical", "scans"),
            (keys.map_submit("r2"), submission(), "forged", "rid"),
        ]
        for key, msg, code, field in cases:
            with pytest.raises(RemoteError) as info:
                await robot.ask(key, msg, expected=Ack, timeout_s=5)
            assert (info.value.error.code, info.value.error.field) == (code, field)
        after = await robot.ask(keys.MAP_SUMMARY, Ack(), expected=MapSummary, timeout_s=5)
        assert after.map_sha256 == empty.map_sha256 and after.submissions == 0
        team = await robot.ask(keys.TEAM, Ack(), expected=TeamState, timeout_s=5)
        assert team.robots == []
        assert after.refusals == {"forged": 1, "unphysical": 2}

        # Counters go forward within a run: a later report, then an earlier one.
        await robot.ask(keys.team_report("r1"), state(tick=9, incarnation=7), expected=Ack, timeout_s=5)
        with pytest.raises(RemoteError) as info:
            await robot.ask(keys.team_report("r1"), state(tick=8, incarnation=7), expected=Ack, timeout_s=5)
        assert (info.value.error.code, info.value.error.field) == ("backwards", "tick")
        # A new run (another incarnation) starts its ticks again.
        await robot.ask(keys.team_report("r1"), state(tick=1, incarnation=8), expected=Ack, timeout_s=5)
        for seq in (0, 2):
            await robot.ask(keys.map_submit("r1"), submission(seq=seq), expected=SubmissionReceipt, timeout_s=5)
        resent = await robot.ask(keys.map_submit("r1"), submission(seq=0), expected=SubmissionReceipt, timeout_s=5)
        assert resent.status == "accepted"  # a resend: the original receipt
        with pytest.raises(RemoteError) as info:  # never seen, yet below what this run has sent
            await robot.ask(keys.map_submit("r1"), submission(seq=1), expected=SubmissionReceipt, timeout_s=5)
        assert (info.value.error.code, info.value.error.field) == ("backwards", "seq")
    finally:
        aggregator.stop()
        await asyncio.wait_for(task, 10)


# ---------------------------------------------------------------- runs of one robot


def test_a_new_run_is_new_data_and_a_resend_within_a_run_is_never_paid_twice() -> None:
    store = MapStore(GEOMETRY, ECONOMY)
    first = store.submit(submission(seq=0, incarnation=7))
    again = store.submit(submission(seq=0, incarnation=7))
    assert first.status == "accepted" and first.revenue > 0 and again == first
    assert store.counts["duplicates"] == 1
    # The robot restarted: its seq 0 again, new data somewhere else of the same local map.
    cells = np.full((84, 84), UNMAPPED, dtype=np.uint8)
    cells[40:60, 40:60] = encode_cells(False, 2.0, error_scale=ECONOMY.emax)
    scan = ScanRecord(scan_id=100, pose=PoseData(x_m=1.5, y_m=1.5, theta_rad=0.0), error_cells2=2.0)
    restarted = LocalMapSubmission(rid="r1", seq=0, index=(1, 1), cells_rle=rle.compress(cells), scans=[scan],
                                   incarnation=8)
    assert store.physical_problem(restarted) is None
    second = store.submit(restarted)
    assert second.status == "accepted" and second.incarnation == 8 and second.revenue > 0
    assert store.counts["duplicates"] == 1
    assert store.revenue["r1"] == pytest.approx(first.revenue + second.revenue)
