"""Cost of the Coalition Arbiter (3.2.1, 5.2.2): the pure allocation, then whole auctions over Zenoh.

1. ``book``: a CoalitionBook with R robots, half of them proposing and the other
   half bidding on every proposal (random m and es from a seeded Generator);
   every robot views; one ``end_tick`` closes all the auctions and allocates
   them with the purge of fig. 3.2. The table gives µs per ``end_tick`` and the
   coalitions formed, and checks that every repeat gives the same book digest.
2. ``zenoh``: the arbiter actor in lockstep behind an in-process router on
   loopback, R robot Buses holding tokens; one auction cycle is three ticks
   (propose; view + bid; leave), each closed by a commit as the conductor sends
   it; every robot views in the second tick, so the auctions close at its barrier.
   The table gives ms per cycle and arbiter requests per second.

    .venv/bin/python bench/arbiter.py [--repeats 50] [--cycles 20]
"""

from __future__ import annotations

import argparse
import asyncio
import time

import numpy as np
import zenoh

from agora.agents.runtime.ports import free_loopback_endpoint
from agora.agents.arbiter.actor import CoalitionArbiter
from agora.agents.arbiter.book import CoalitionBook
from agora.agents.runtime import keys
from agora.agents.runtime.bus import Bus
from agora.agents.runtime.zenoh_config import client_config, router_config
from agora.schemas.coalition import (
    Bid,
    CoalitionReceipt,
    CoalitionRegion,
    LeaveRequest,
    OpenProposals,
    Proposal,
    ViewRequest,
)
from agora.schemas.common import Ack, CommitRequest, PoseData
from agora.schemas.compute import Economy

ECONOMY = Economy(km=1.0, ks=0.5, emax=20.0)


def _proposal(sup: str, seq: int, expiry: int) -> Proposal:
    """Each supervisor's area 6 m east of the previous one's (r01 at 2.52 m), so that none crowds another."""
    x_m = 2.52 + 6.0 * (int(sup.lstrip("r")) - 1)
    return Proposal(supervisor=sup, seq=seq, pose=PoseData(x_m=x_m, y_m=2.0, theta_rad=0.0),
                    cov_xy_m2=np.diag([1e-4, 1e-4]), error_cells2=2.0,
                    region=CoalitionRegion(centre_x_m=x_m, centre_y_m=2.52), expiry_tick=expiry,
                    supervisor_cost=3.0)


def _book_once(robots: int, seed: int) -> tuple[float, int, int, str]:
    rng = np.random.default_rng(seed)
    book = CoalitionBook(km=ECONOMY.km, ks=ECONOMY.ks, emax=ECONOMY.emax)
    rids = [f"r{i + 1:02d}" for i in range(robots)]
    for rid in rids:
        book.robot_alive(rid)
    supervisors, explorers = rids[: robots // 2], rids[robots // 2:]
    for sup in supervisors:
        book.apply(_proposal(sup, 0, expiry=10))
    bids = 0
    for seq, rid in enumerate(explorers):
        for sup in supervisors:
            book.apply(Bid(bidder=rid, seq=seq * 100 + bids, proposal_id=f"{sup}:0", value=float(rng.uniform(0, 1)),
                           expected_revenue=float(rng.uniform(0, 5)), error_cells2=float(rng.uniform(0, 20))))
            bids += 1
    for rid in rids:
        book.view(rid)
    started = time.perf_counter_ns()
    events = book.end_tick(0)
    elapsed_us = (time.perf_counter_ns() - started) / 1e3
    return elapsed_us, bids, sum(e.kind == "formed" for e in events), book.digest()


def bench_book(repeats: int) -> None:
    print("| robots | proposals | bids | end_tick µs (mean) | p95 µs | coalitions | same digest |")
    print("|--------|-----------|------|--------------------|--------|------------|-------------|")
    for robots in (2, 4, 8, 16, 32, 64):
        runs = [_book_once(robots, seed=7) for _ in range(repeats)]
        times = np.array([r[0] for r in runs])
        _, bids, formed, _ = runs[0]
        same = len({r[3] for r in runs}) == 1
        print(f"| {robots:6d} | {robots // 2:9d} | {bids:4d} | {times.mean():18.1f} | {np.percentile(times, 95):6.1f} "
              f"| {formed:10d} | {'yes' if same else 'NO':>11} |")


async def _cycles(robots: int, cycles: int) -> tuple[float, int]:
    endpoint = free_loopback_endpoint()
    conf = router_config(endpoint)
    conf.insert_json5("scouting/delay", "0")
    router = zenoh.open(conf)
    buses: list[Bus] = []
    try:
        rids = [f"r{i + 1}" for i in range(robots)]
        for rid in rids:
            bus = Bus.open(client_config(endpoint), mission="bench", name=rid)
            bus.declare_token(keys.alive("robot", rid))
            buses.append(bus)
        arbiter = CoalitionArbiter(Bus.open(client_config(endpoint), mission="bench"), economy=ECONOMY,
                                   lockstep=True)
        task = asyncio.get_running_loop().create_task(arbiter.run())
        await arbiter.started.wait()
        await arbiter.wait_for_robots(rids)
        by_rid = dict(zip(rids, buses, strict=True))
        supervisors, explorers = rids[: robots // 2], rids[robots // 2:]
        tick, requests = 1, 0
        started = time.perf_counter()
        for seq in range(1, cycles + 1):
            await asyncio.gather(*(by_rid[s].ask(keys.coalition_request(s, "propose"), _proposal(s, seq, tick + 5),
                                                 expected=CoalitionReceipt) for s in supervisors))
            requests += len(supervisors)
            await by_rid[rids[0]].ask(keys.clock_commit(arbiter.id), CommitRequest(tick=tick), expected=Ack)
            tick += 1

            async def view_and_bid(rid: str, n: int, seq: int = seq) -> None:
                seen = await by_rid[rid].ask(keys.coalition_request(rid, "view"), ViewRequest(rid=rid),
                                             expected=OpenProposals)
                for k, p in enumerate(seen.proposals):
                    await by_rid[rid].ask(keys.coalition_request(rid, "bid"),
                                          Bid(bidder=rid, seq=seq * 1000 + k, proposal_id=p.proposal_id,
                                              value=0.5, expected_revenue=1.0 + n, error_cells2=2.0),
                                          expected=CoalitionReceipt)

            await asyncio.gather(*(view_and_bid(rid, n) for n, rid in enumerate(explorers)),
                                 *(by_rid[s].ask(keys.coalition_request(s, "view"), ViewRequest(rid=s),
                                                 expected=OpenProposals)
                                   for s in supervisors))  # every robot views: the auctions close at this barrier
            requests += len(explorers) * (1 + len(supervisors)) + len(supervisors)
            await by_rid[rids[0]].ask(keys.clock_commit(arbiter.id), CommitRequest(tick=tick), expected=Ack)
            tick += 1
            coalitions = arbiter.book.coalitions
            assert len(coalitions) == min(len(supervisors), len(explorers)), coalitions
            await asyncio.gather(*(by_rid[c.supervisor].ask(keys.coalition_request(c.supervisor, "leave"),
                                                            LeaveRequest(rid=c.supervisor, seq=seq * 1000 + 999,
                                                                         coalition_id=cid),
                                                            expected=CoalitionReceipt)
                                   for cid, c in sorted(coalitions.items())))
            requests += len(coalitions)
            await by_rid[rids[0]].ask(keys.clock_commit(arbiter.id), CommitRequest(tick=tick), expected=Ack)
            tick += 1
            assert not arbiter.book.coalitions
        elapsed = time.perf_counter() - started
        arbiter.stop()
        await task
        return elapsed, requests
    finally:
        for bus in buses:
            bus.close()
        router.close()


def bench_zenoh(cycles: int) -> None:
    print("| robots | cycles | ms per cycle (3 ticks) | requests | requests/s |")
    print("|--------|--------|------------------------|----------|------------|")
    for robots in (2, 4, 8):
        elapsed, requests = asyncio.run(_cycles(robots, cycles))
        print(f"| {robots:6d} | {cycles:6d} | {1000 * elapsed / cycles:22.1f} | {requests:8d} "
              f"| {requests / elapsed:10.0f} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=50, help="end_tick repeats per size")
    parser.add_argument("--cycles", type=int, default=20, help="auction cycles per size over Zenoh")
    args = parser.parse_args()
    bench_book(args.repeats)
    print()
    bench_zenoh(args.cycles)


if __name__ == "__main__":
    main()
