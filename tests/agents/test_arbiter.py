"""The Coalition Arbiter actor's logic on the in-process bus (3.2.1, 5.2.2).

Robots here are LocalBuses holding ``alive/robot/{rid}`` tokens and subscribing
to ``coalitions/events``; the arbiter is the real actor, on the same codec, keys
and liveliness as over Zenoh (tests/agents/test_bus.py holds the two buses to one
contract). The arbiter daemon over a real router, as a process, is the slow test
below. The lockstep clock is driven by the
test asking ``clock/commit/coalition-arbiter`` as the conductor does.
"""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator, Callable

import numpy as np
import pytest

from agora.agents.arbiter.actor import CoalitionArbiter
from agora.agents.runtime import keys
from agora.agents.runtime.bus import Bus, RemoteError
from agora.schemas.coalition import (
    ArbiterSummary,
    Bid,
    CoalitionEvent,
    CoalitionReceipt,
    CoalitionRegion,
    LeaveRequest,
    OpenProposals,
    Proposal,
    ViewRequest,
)
from agora.schemas.common import Ack, CommitRequest, PoseData
from agora.schemas.compute import Economy

pytestmark = [pytest.mark.timeout(30), pytest.mark.usefixtures("asyncio_debug")]
WAIT_S = 10.0


def proposal(sup: str, seq: int, *, expiry: int, rule: str = "first_price_sealed_bid",
             at: tuple[float, float] = (2.52, 2.52)) -> Proposal:
    return Proposal(supervisor=sup, seq=seq, pose=PoseData(x_m=2.0, y_m=3.0, theta_rad=0.25),
                    cov_xy_m2=np.diag([1e-4, 2e-4]), error_cells2=2.5,
                    region=CoalitionRegion(centre_x_m=at[0], centre_y_m=at[1]), expiry_tick=expiry,
                    supervisor_cost=3.0, allocation_rule=rule)


def bid(bidder: str, pid: str, seq: int, *, m: float = 1.0, value: float = 0.5, es: float = 2.0) -> Bid:
    return Bid(bidder=bidder, seq=seq, proposal_id=pid, value=value, expected_revenue=m, error_cells2=es)


class Robot:
    """A robot's side of the arbiter: its bus, its token and the events it hears."""

    def __init__(self, bus: Bus, rid: str) -> None:
        self.bus = bus
        self.rid = rid
        self.events: asyncio.Queue[CoalitionEvent] = asyncio.Queue()
        bus.subscribe(keys.COALITION_EVENTS, self._on_event, expected=CoalitionEvent)
        bus.declare_token(keys.alive("robot", rid))

    def _on_event(self, _key: str, event: CoalitionEvent) -> None:
        if self.rid in event.affected:
            self.events.put_nowait(event)

    async def next_event(self) -> CoalitionEvent:
        return await asyncio.wait_for(self.events.get(), WAIT_S)

    async def ask(self, suffix: str, msg: object, expected: type = CoalitionReceipt) -> object:
        return await self.bus.ask(suffix, msg, expected=expected, timeout_s=WAIT_S)

    async def view(self) -> OpenProposals:
        return await self.ask(keys.coalition_request(self.rid, "view"), ViewRequest(rid=self.rid), OpenProposals)


@pytest.fixture
async def arbiters(open_local_bus: Callable[..., Bus]) -> AsyncIterator[Callable]:
    """``await start(lockstep=..., robots=[...])`` → (arbiter, {rid: Robot}); robots are kept across starts."""
    running: list[tuple[CoalitionArbiter, asyncio.Task[None]]] = []
    robots: dict[str, Robot] = {}

    async def start(*, lockstep: bool, rids: tuple[str, ...] = ("r1", "r2"),
                    tick_period_s: float = 0.05) -> tuple[CoalitionArbiter, dict[str, Robot]]:
        arbiter = CoalitionArbiter(open_local_bus("arbiter"), economy=Economy(km=1.0, ks=0.5, emax=20.0),
                                   lockstep=lockstep, tick_period_s=tick_period_s)
        task = asyncio.get_running_loop().create_task(arbiter.run())
        running.append((arbiter, task))
        await asyncio.wait_for(arbiter.started.wait(), WAIT_S)
        for rid in rids:
            if rid not in robots:
                robots[rid] = Robot(open_local_bus(rid), rid)
        await arbiter.wait_for_robots(rids, timeout_s=WAIT_S)
        return arbiter, {rid: robots[rid] for rid in rids}

    try:
        yield start
    finally:
        for arbiter, task in running:
            arbiter.stop()
            await asyncio.wait_for(task, WAIT_S)


async def commit(robot: Robot, tick: int) -> None:
    reply = await robot.bus.ask(keys.clock_commit("coalition-arbiter"), CommitRequest(tick=tick), expected=Ack,
                                timeout_s=WAIT_S)
    assert reply.detail == f"committed {tick}"


async def test_propose_view_bid_forms_a_coalition_both_robots_hear_of(arbiters):
    _, robots = await arbiters(lockstep=False)
    r1, r2 = robots["r1"], robots["r2"]
    tick = (await r1.view()).tick
    receipt = await r1.ask(keys.coalition_request("r1", "propose"), proposal("r1", 1, expiry=tick + 1000))
    assert (receipt.status, receipt.ref) == ("accepted", "r1:1")
    seen = await r2.view()
    (offer,) = seen.proposals
    assert (offer.proposal_id, offer.pose.x_m, offer.supervisor_cost) == ("r1:1", 2.0, 3.0)
    assert (await r2.ask(keys.coalition_request("r2", "bid"), bid("r2", "r1:1", 1, value=0.6))).status == "accepted"
    # r2 was the only robot left to view: the auction closes on the arbiter's clock, long before expiry.
    for robot in (r1, r2):
        event = await robot.next_event()
        assert (event.kind, event.coalition_id, event.supervisor, event.members) == ("formed", "r1:1", "r1", ["r2"])
        assert event.shares == {"r2": 0.6} and event.region.side_cells == 252
    (coalition,) = (await r1.view()).coalitions
    assert (coalition.supervisor, coalition.members) == ("r1", ["r2"])
    summary = await r1.ask(keys.COALITION_SUMMARY, Ack(), ArbiterSummary)
    assert (summary.proposals, summary.bids, summary.formed, summary.open_proposals) == (1, 1, 1, 0)


async def test_a_robot_whose_token_goes_dissolves_its_coalition_and_the_partner_hears(arbiters, open_local_bus):
    arbiter, robots = await arbiters(lockstep=False, rids=("r1", "r2", "r3"))
    r1, r2, r3 = robots["r1"], robots["r2"], robots["r3"]
    tick = (await r1.view()).tick
    await r1.ask(keys.coalition_request("r1", "propose"), proposal("r1", 1, expiry=tick + 1000))
    await r3.view()
    await r2.ask(keys.coalition_request("r2", "bid"), bid("r2", "r1:1", 1))  # bidding counts as viewing
    assert (await r1.next_event()).kind == "formed"
    assert (await r2.next_event()).kind == "formed"
    r2.bus.close()  # its liveliness token goes with its session
    event = await r1.next_event()
    assert (event.kind, event.coalition_id, event.reason, event.cause) == ("dissolved", "r1:1", "robot_gone", "r2")
    assert (await r3.view()).coalitions == []
    receipt = await r1.ask(keys.coalition_request("r1", "propose"), proposal("r1", 2, expiry=tick + 1000))
    assert receipt.status == "accepted"
    assert "r2" not in arbiter.book.alive  # r1 is free to propose again


async def test_running_free_an_unviewed_auction_expires_on_the_arbiters_clock(arbiters):
    _, robots = await arbiters(lockstep=False)
    r1 = robots["r1"]
    tick = (await r1.view()).tick
    receipt = await r1.ask(keys.coalition_request("r1", "propose"), proposal("r1", 1, expiry=tick + 6))
    event = await r1.next_event()  # r2 never looks: nobody bids
    assert (event.kind, event.coalition_id, event.reason, event.affected) == ("unfilled", "r1:1", "expired", ["r1"])
    assert event.tick == tick + 6 and receipt.tick < tick + 6
    assert (await r1.view()).proposals == []


async def test_lockstep_stages_requests_until_the_barrier(arbiters):
    arbiter, robots = await arbiters(lockstep=True)
    r1, r2 = robots["r1"], robots["r2"]
    receipt = await r1.ask(keys.coalition_request("r1", "propose"), proposal("r1", 1, expiry=5))
    assert (receipt.status, receipt.tick) == ("staged", 1)
    assert (await r2.view()).proposals == []  # reads during tick 1 see the end of tick 0
    with pytest.raises(RemoteError) as info:
        await r2.ask(keys.coalition_request("r2", "bid"), bid("r2", "r1:1", 1))
    assert info.value.error.code == "unknown_proposal"
    await commit(r1, 1)
    seen = await r2.view()
    assert seen.tick == 2 and [p.proposal_id for p in seen.proposals] == ["r1:1"]
    assert (await r2.ask(keys.coalition_request("r2", "bid"), bid("r2", "r1:1", 2))).status == "staged"
    assert arbiter.book.coalitions == {}
    await commit(r1, 2)
    event = await r2.next_event()
    assert (event.kind, event.members, event.tick, event.reason) == ("formed", ["r2"], 2, "allocated")


async def _auction_in_order(arbiters, order: list[tuple[str, str]]) -> tuple[CoalitionEvent, str]:
    """Tick 1: r1 proposes; tick 2: r2 and r3 view and bid in ``order``; the formed event and the book digest."""
    arbiter, robots = await arbiters(lockstep=True, rids=("r1", "r2", "r3"))
    await robots["r1"].ask(keys.coalition_request("r1", "propose"), proposal("r1", 1, expiry=9))
    await commit(robots["r1"], 1)
    fitness_m = {"r2": 1.0, "r3": 2.0}  # r3's coalition is the fitter one
    for rid, step in order:
        if step == "view":
            await robots[rid].view()
        else:
            await robots[rid].ask(keys.coalition_request(rid, "bid"), bid(rid, "r1:1", 1, m=fitness_m[rid]))
    await commit(robots["r1"], 2)
    event = await robots["r1"].next_event()
    digest = await arbiter.ask(arbiter.book.digest, timeout_s=WAIT_S)
    arbiter.stop()
    await arbiter.wait_stopped()
    return event, digest


async def test_lockstep_gives_the_same_coalition_whatever_the_arrival_order(arbiters):
    # Were the auction closed the moment the last robot viewed it, each of the first two orders
    # would shut out the robot that bids last; at the barrier every view and bid of the tick is in.
    orders = [
        [("r2", "view"), ("r2", "bid"), ("r3", "view"), ("r3", "bid")],
        [("r3", "view"), ("r3", "bid"), ("r2", "view"), ("r2", "bid")],
        [("r2", "view"), ("r3", "view"), ("r3", "bid"), ("r2", "bid")],
    ]
    outcomes = [await _auction_in_order(arbiters, order) for order in orders]
    events = [event for event, _ in outcomes]
    assert events[0].members == ["r3"] and events[0].reason == "allocated"
    assert events[0] == events[1] == events[2]
    assert len({digest for _, digest in outcomes}) == 1


def forged(msg: object, **fields: object) -> object:
    """``msg`` with fields its own checks would refuse, as a faulty or hostile robot might send it."""
    for name, value in fields.items():
        object.__setattr__(msg, name, value)
    return msg


async def test_bad_requests_get_typed_errors_and_change_nothing(arbiters, open_local_bus):
    arbiter, robots = await arbiters(lockstep=True, rids=("r1", "r2", "r3", "r4"))
    r1, r2, r3 = robots["r1"], robots["r2"], robots["r3"]
    await r1.ask(keys.coalition_request("r1", "propose"), proposal("r1", 1, expiry=3))
    await commit(r1, 1)
    await r2.ask(keys.coalition_request("r2", "bid"), bid("r2", "r1:1", 1))
    await commit(r1, 2)
    await commit(r1, 3)  # r1's auction expires: r1 and r2 form coalition r1:1
    assert (await r1.next_event()).kind == "formed"
    await r3.ask(keys.coalition_request("r3", "propose"), proposal("r3", 1, expiry=9))
    await commit(r1, 4)
    before = await arbiter.ask(arbiter.book.digest, timeout_s=WAIT_S)
    stranger = open_local_bus("stranger")  # holds no liveliness token
    cases = [
        (keys.coalition_request("r2", "bid"), ViewRequest(rid="r2"), "malformed", "t"),
        (keys.coalition_request("r2", "bid"), bid("r2", "r3:1", 2, value=1.5), "malformed", "value"),
        (keys.coalition_request("r4", "propose"),
         forged(proposal("r4", 1, expiry=9), cov_xy_m2=np.array([[-1.0, 0.0], [0.0, 1.0]])), "malformed",
         "cov_xy_m2"),
        (keys.coalition_request("r4", "propose"),
         forged(proposal("r4", 1, expiry=9), cov_xy_m2=np.array([[1.0, 0.5], [0.0, 1.0]])), "malformed", "cov_xy_m2"),
        (keys.coalition_request("r4", "view"), forged(ViewRequest(rid="r4"), rid="r4/x"), "malformed", "ViewRequest"),
        (keys.coalition_request("r9", "bid"), bid("r9", "r3:1", 1), "not_alive", "bidder"),
        (keys.coalition_request("r3", "bid"), bid("r3", "r3:1", 2), "own_proposal", "bidder"),
        (keys.coalition_request("r2", "bid"), bid("r2", "r7:1", 2), "unknown_proposal", "proposal_id"),
        (keys.coalition_request("r4", "bid"), bid("r4", "r1:1", 2), "expired", "proposal_id"),
        (keys.coalition_request("r2", "propose"), proposal("r2", 2, expiry=20), "in_coalition", "supervisor"),
        (keys.coalition_request("r1", "propose"), proposal("r1", 2, expiry=20), "in_coalition", "supervisor"),
        (keys.coalition_request("r3", "propose"), proposal("r3", 2, expiry=20), "already_proposed", "supervisor"),
        (keys.coalition_request("r4", "propose"), proposal("r4", 2, expiry=5), "expired", "expiry_tick"),
        (keys.coalition_request("r4", "propose"), proposal("r4", 2, expiry=20, rule="english"), "unknown_rule",
         "allocation_rule"),
        (keys.coalition_request("r3", "leave"), LeaveRequest(rid="r3", seq=2, coalition_id="r1:1"), "not_member",
         "rid"),
        (keys.coalition_request("r3", "leave"), LeaveRequest(rid="r3", seq=2, coalition_id="r3:1"), "not_member",
         "coalition_id"),
        # A request in another robot's name, on the sender's own key: what access control would let through.
        (keys.coalition_request("r4", "leave"), LeaveRequest(rid="r1", seq=7, coalition_id="r1:1"), "forged", "rid"),
        (keys.coalition_request("r4", "bid"), bid("r2", "r3:1", 3), "forged", "bidder"),
        (keys.coalition_request("r4", "view"), ViewRequest(rid="r2"), "forged", "rid"),
    ]
    for suffix, msg, code, field in cases:
        with pytest.raises(RemoteError) as info:
            await stranger.ask(suffix, msg, expected=CoalitionReceipt, timeout_s=WAIT_S)
        assert (info.value.error.code, info.value.error.field) == (code, field), info.value.error
    assert arbiter.staged == [] and await arbiter.ask(arbiter.book.digest, timeout_s=WAIT_S) == before
    await commit(r1, 5)
    seen = await r1.view()
    assert [c.coalition_id for c in seen.coalitions] == ["r1:1"] and [p.proposal_id for p in seen.proposals] == [
        "r3:1"]
    summary = await r1.ask(keys.COALITION_SUMMARY, Ack(), ArbiterSummary)
    assert summary.refused["malformed"] == 5 and summary.refused["not_alive"] == 1
    assert summary.refused["not_member"] == 2 and summary.refused["expired"] == 2 and summary.refused["forged"] == 3
    assert (summary.proposals, summary.bids, summary.formed) == (2, 1, 1) and arbiter.late_refusals == 0


@pytest.mark.slow
async def test_a_collaboration_mission_runs_the_arbiter_on_the_lockstep_clock(tmp_path):
    from agora.deploy.mission import MissionConfig, run_mission

    cfg = MissionConfig(robots=2, steps=4, workers=0, record=False, metrics_every=0, mode="collaboration",
                        out=tmp_path / "collab")
    report = (await run_mission(cfg)).report
    # Committed at every barrier, the final tick's included: the arbiter is one tick past the last.
    assert report["coalitions"]["tick"] == report["iterations"] + 2
    assert report["coalitions"]["refused"] == {}
    independent = (await run_mission(MissionConfig(robots=2, steps=4, workers=0, record=False, metrics_every=0,
                                                   out=tmp_path / "alone"))).report
    assert "coalitions" not in independent
    with pytest.raises(ValueError, match="unknown mode 'swarm'"):
        MissionConfig(mode="swarm")


@pytest.mark.timeout(60)
@pytest.mark.slow
async def test_the_arbiter_daemon_forms_coalitions_and_stops_cleanly_on_sigint(zenoh_router, mission, open_bus):
    from tests.deploy.procs import Daemon

    robots = {rid: Robot(open_bus(rid), rid) for rid in ("r1", "r2")}
    seen = asyncio.Event()
    token = keys.alive("coalition-arbiter", "coalition-arbiter")
    open_bus("watch").watch_liveliness(keys.alive_all("coalition-arbiter"),
                                       lambda key, alive: alive and key == token and seen.set())
    daemon = Daemon("arbiter", ["agent", "coalition-arbiter", "--mission", mission, "--connect", zenoh_router,
                                "--mode", "client", "--period", "0.05"])
    try:
        await asyncio.wait_for(seen.wait(), 40)  # its token goes up once it knows the live robots
        r1, r2 = robots["r1"], robots["r2"]
        tick = (await r1.view()).tick
        await r1.ask(keys.coalition_request("r1", "propose"), proposal("r1", 1, expiry=tick + 1000))
        await r2.ask(keys.coalition_request("r2", "bid"), bid("r2", "r1:1", 1))
        event = await r1.next_event()
        assert (event.kind, event.members) == ("formed", ["r2"])
        daemon.interrupt()
        assert await asyncio.to_thread(daemon.wait_exit, timeout_s=10) == 0, daemon.report()
    finally:
        daemon.close()


async def test_lockstep_applies_a_departure_and_conflicting_leaves_at_the_barrier(arbiters):
    arbiter, robots = await arbiters(lockstep=True, rids=("r1", "r2", "r3", "r4"))
    r1, r2, r3, r4 = (robots[r] for r in ("r1", "r2", "r3", "r4"))
    await r1.ask(keys.coalition_request("r1", "propose"), proposal("r1", 1, expiry=2))
    await r3.ask(keys.coalition_request("r3", "propose"), proposal("r3", 1, expiry=2, at=(8.0, 2.52)))
    await commit(r1, 1)
    await r2.ask(keys.coalition_request("r2", "bid"), bid("r2", "r1:1", 1))
    await r4.ask(keys.coalition_request("r4", "bid"), bid("r4", "r3:1", 1))
    await commit(r1, 2)
    assert {(await r.next_event()).kind for r in (r1, r2, r3, r4)} == {"formed"}
    # Tick 3: both members of r1:1 leave it, and r4 goes away.
    r2_leaves = LeaveRequest(rid="r2", seq=2, coalition_id="r1:1")
    assert (await r2.ask(keys.coalition_request("r2", "leave"), r2_leaves)).status == "staged"
    r1_leaves = LeaveRequest(rid="r1", seq=2, coalition_id="r1:1")
    assert (await r1.ask(keys.coalition_request("r1", "leave"), r1_leaves)).status == "staged"
    r4.bus.close()
    await arbiter.wait_for_robots(["r4"], alive=False, timeout_s=WAIT_S)
    assert [c.coalition_id for c in (await r3.view()).coalitions] == ["r1:1", "r3:1"]  # until the barrier
    await commit(r1, 3)
    # Canonical order: r1's leave dissolves the coalition; r2's then finds nothing to leave.
    event = await r2.next_event()
    assert (event.kind, event.coalition_id, event.reason, event.cause) == ("dissolved", "r1:1", "supervisor_left",
                                                                           "r1")
    event = await r3.next_event()
    assert (event.kind, event.coalition_id, event.reason, event.cause) == ("dissolved", "r3:1", "robot_gone", "r4")
    assert (await r3.view()).coalitions == [] and arbiter.late_refusals == 1
    assert ((await r1.next_event()).coalition_id, arbiter.book.summary().dissolved) == ("r1:1", 2)


async def test_a_robot_that_stops_in_a_coalition_leaves_it_and_its_partner_is_free(arbiters):
    """An explorer that stops for good (its error beyond the limit, its battery empty) tells the arbiter:
    its supervisor would otherwise stand as a landmark for nobody until the coalition times out."""
    from agora.agents.robot.coalition_member import CoalitionMember
    from agora.agents.robot.collaboration import Collaboration
    from agora.agents.robot.services import ServiceClient
    from agora.robot_core.motion import default_robot_file

    _, robots = await arbiters(lockstep=False)
    r1, r2 = robots["r1"], robots["r2"]
    tick = (await r1.view()).tick
    await r1.ask(keys.coalition_request("r1", "propose"), proposal("r1", 1, expiry=tick + 1000))
    await r2.ask(keys.coalition_request("r2", "bid"), bid("r2", "r1:1", 1))
    assert (await r1.next_event()).kind == "formed"
    assert (await r2.next_event()).kind == "formed"
    toml = default_robot_file().read_text()
    member = CoalitionMember(rid="r2", robot_toml=toml, emax=20.0, cell_m=0.02, seq=1)
    explorer = Collaboration(ServiceClient(r2.bus, rid="r2", timeout_s=WAIT_S), member, explorers=1, emax=20.0)
    await member.refresh(explorer.client, considering=False)
    assert member.coalition is not None and member.coalition.coalition_id == "r1:1"
    await explorer.leave_when_stopping(tick + 1, "battery empty")
    event = await r1.next_event()
    assert (event.kind, event.coalition_id, event.reason, event.cause) == ("dissolved", "r1:1", "explorer_left", "r2")
    assert (await r1.view()).coalitions == []
    # A robot that stops outside any coalition has nothing to leave and asks nothing.
    await member.refresh(explorer.client, considering=False)
    await explorer.leave_when_stopping(tick + 2, "battery empty")
    summary = await r1.ask(keys.COALITION_SUMMARY, Ack(), ArbiterSummary)
    assert (summary.formed, summary.dissolved, summary.refused) == (1, 1, {})


async def test_an_explorer_that_joins_a_coalition_while_idle_starts_counting_afresh(open_local_bus):
    """Idle iterations before a coalition formed do not count against it: an explorer idle for 29 iterations
    that joined one otherwise left it on its next iteration (or stopped, at the idle limit of 30). The
    collaboration part tells the robot when the coalition changed; the robot then counts afresh."""
    from agora.agents.robot.coalition_member import CoalitionMember
    from agora.agents.robot.collaboration import Collaboration
    from agora.agents.robot.services import ServiceClient
    from agora.robot_core.behaviours import default_registry
    from agora.robot_core.behaviours.base import RobotContext
    from agora.robot_core.control import BehaviourControl
    from agora.robot_core.geometry import Pose
    from agora.robot_core.local_map import LocalMap, MapGeometry
    from agora.robot_core.motion import default_robot_file, parse_robot_file
    from agora.schemas.coalition import Coalition

    bus = open_local_bus("r2")
    toml = default_robot_file().read_text()
    member = CoalitionMember(rid="r2", robot_toml=toml, emax=20.0, cell_m=0.02, seq=1)
    explorer = Collaboration(ServiceClient(bus, rid="r2", timeout_s=WAIT_S), member, explorers=1, emax=20.0)
    control = BehaviourControl(default_registry(discover=False), ["LOCAL_AREA_EXPLORATION", "CLOSE_LOOP"])
    geometry = MapGeometry()
    coalition = Coalition(coalition_id="r1:1", supervisor="r1", members=["r2"], shares={"r2": 0.5},
                          region=CoalitionRegion(centre_x_m=5.0, centre_y_m=5.0), formed_tick=40)

    def context(coalition: Coalition | None) -> RobotContext:
        return RobotContext(rid="r2", tick=41, pose=Pose(5.0, 5.0, 0.0), cov_xy_m2=np.zeros((2, 2)),
                            error_cells2=1.0, battery=0.5,
                            local_map=LocalMap.empty(geometry, geometry.index_for(5.0, 5.0)),
                            motion=parse_robot_file(toml), robot_toml=toml, economy=Economy(), coalition=coalition)

    def follow(coalition: Coalition | None) -> bool:
        return explorer.follow(context(coalition), control, cov=np.zeros((2, 2)), robot_toml=toml)

    assert not follow(None)  # no coalition before, none now
    assert follow(coalition)  # joined: the robot's idle count starts afresh
    assert explorer.travel_legs == 0
    assert not follow(coalition)  # the same coalition, a later iteration: the count goes on
    assert follow(None)  # the coalition ended: afresh again


async def test_commits_and_request_counters_that_go_backwards_are_refused_and_a_new_run_counts_afresh(
        arbiters, open_local_bus):
    # Issue 26, point 3: ticks and sequence numbers never go backwards within one run of a robot.
    arbiter, robots = await arbiters(lockstep=True, rids=("r1", "r2"))
    r1 = robots["r1"]
    await commit(r1, 1)
    await commit(r1, 2)
    assert (await r1.ask(keys.coalition_request("r1", "propose"), proposal("r1", 5, expiry=9))).status == "staged"
    before = await arbiter.ask(arbiter.book.digest, timeout_s=WAIT_S)
    with pytest.raises(RemoteError) as info:
        await r1.bus.ask(keys.clock_commit("coalition-arbiter"), CommitRequest(tick=1), expected=Ack,
                         timeout_s=WAIT_S)
    assert (info.value.error.code, info.value.error.field) == ("backwards", "tick")
    with pytest.raises(RemoteError) as info:
        await r1.ask(keys.coalition_request("r1", "leave"), LeaveRequest(rid="r1", seq=3, coalition_id="r1:1"))
    assert (info.value.error.code, info.value.error.field) == ("backwards", "seq")
    # Neither refusal changed anything: the staged proposal is still the one, the book the same.
    assert [p.proposal_id for p in arbiter.staged] == ["r1:5"]
    assert await arbiter.ask(arbiter.book.digest, timeout_s=WAIT_S) == before
    await commit(r1, 2)  # the conductor asking again: answered, nothing applied twice
    assert arbiter.book.auctions == {}
    await commit(r1, 3)
    assert list(arbiter.book.auctions) == ["r1:5"]

    r1.bus.close()  # r1's run ends (its token goes) and a new run starts counting from 1
    await arbiter.wait_for_robots(["r1"], alive=False, timeout_s=WAIT_S)
    await commit(robots["r2"], 4)
    again = Robot(open_local_bus("r1-again"), "r1")
    await arbiter.wait_for_robots(["r1"], timeout_s=WAIT_S)
    receipt = await again.ask(keys.coalition_request("r1", "propose"), proposal("r1", 1, expiry=20))
    assert (receipt.status, receipt.ref) == ("staged", "r1:1")
    summary = await again.ask(keys.COALITION_SUMMARY, Ack(), ArbiterSummary)
    assert summary.refused["backwards"] == 2

