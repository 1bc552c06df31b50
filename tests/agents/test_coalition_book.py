"""The Coalition Arbiter's book (3.2.1, fig. 3.2; 5.2.2), case by case, without a bus."""

from __future__ import annotations

import numpy as np
import pytest

from agora.agents.arbiter.book import CoalitionBook
from agora.schemas.coalition import Bid, CoalitionReceipt, CoalitionRegion, LeaveRequest, Proposal
from agora.schemas.common import ErrorReply, PoseData

pytestmark = pytest.mark.timeout(10)


ELSEWHERE = (8.0, 2.5)
"""An area centre far enough from the default (2.5, 2.5) m that two coalitions do not crowd each other."""


def proposal(sup: str, seq: int = 0, *, expiry: int = 50, rule: str = "first_price_sealed_bid",
             max_explorers: int = 1, at: tuple[float, float] = (2.5, 2.5)) -> Proposal:
    return Proposal(supervisor=sup, seq=seq, pose=PoseData(x_m=2.0, y_m=3.0, theta_rad=0.5),
                    cov_xy_m2=np.diag([1e-4, 2e-4]), error_cells2=3.0,
                    region=CoalitionRegion(centre_x_m=at[0], centre_y_m=at[1]), expiry_tick=expiry,
                    supervisor_cost=4.0, allocation_rule=rule, max_explorers=max_explorers)


def bid(bidder: str, pid: str, *, seq: int = 0, value: float = 0.5, m: float = 1.0, es: float = 2.0) -> Bid:
    return Bid(bidder=bidder, seq=seq, proposal_id=pid, value=value, expected_revenue=m, error_cells2=es)


def make_book(robots: str = "r1 r2 r3", *, km: float = 1.0, ks: float = 0.1, emax: float = 20.0,
              grace: int = 0) -> CoalitionBook:
    book = CoalitionBook(km=km, ks=ks, emax=emax, view_grace_ticks=grace)
    for rid in robots.split():
        book.robot_alive(rid)
    return book


def ok(result: tuple) -> list:
    reply, events = result
    assert isinstance(reply, CoalitionReceipt), reply
    return events


def refused(book: CoalitionBook, request, code: str) -> ErrorReply:
    before = book.digest()
    reply, events = book.apply(request)
    assert isinstance(reply, ErrorReply) and reply.code == code, reply
    assert events == [] and book.digest() == before  # bad input changes nothing
    return reply


def formed(events: list) -> dict[str, list[str]]:
    return {e.coalition_id: e.members for e in events if e.kind in ("formed", "joined")}


# ---------------------------------------------------------------- ranking


def test_fitness_is_km_m_plus_ks_one_minus_es_over_emax():
    book = make_book(km=2.0, ks=0.5, emax=20.0)
    assert book.fitness(bid("r2", "r1:0", m=1.0, es=10.0)) == pytest.approx(2.0 * 1.0 + 0.5 * (1 - 10 / 20))
    assert book.fitness(bid("r2", "r1:0", m=0.0, es=0.0)) == pytest.approx(0.5)


@pytest.mark.parametrize("ks, winner", [(0.5, "r3"), (0.0, "r2")])
def test_the_fittest_potential_coalition_wins_and_the_weights_decide(ks, winner):
    # r2 promises more map data, r3 more accurate data: ks decides which matters more.
    book = make_book(km=2.0, ks=ks, emax=20.0)
    ok(book.apply(proposal("r1", expiry=1)))
    ok(book.apply(bid("r2", "r1:0", m=1.0, es=18.0, value=0.9)))
    ok(book.apply(bid("r3", "r1:0", m=0.9, es=0.0, value=0.1)))
    events = book.end_tick(0)  # both bidders have seen it: every other robot has viewed
    assert formed(events) == {"r1:0": [winner]}
    assert book.coalition_of(winner).supervisor == "r1"
    loser = {"r2", "r3"} - {winner}
    assert book.coalition_of(loser.pop()) is None


def test_first_price_equal_fitness_goes_to_the_higher_bid_at_its_own_price():
    book = make_book()
    ok(book.apply(proposal("r1", expiry=1)))
    ok(book.apply(bid("r2", "r1:0", value=0.4)))
    ok(book.apply(bid("r3", "r1:0", value=0.7)))
    (event,) = book.end_tick(0)
    assert (event.kind, event.members, event.shares) == ("formed", ["r3"], {"r3": 0.7})
    assert event.affected == ["r1", "r3"] and event.reason == "allocated"


def test_a_robot_wins_only_its_best_coalition_and_the_next_bidder_gets_the_other():
    book = make_book("r1 r2 r3 r4")
    ok(book.apply(proposal("r1", expiry=1)))
    ok(book.apply(proposal("r4", expiry=1, at=ELSEWHERE)))
    ok(book.apply(bid("r2", "r1:0", seq=1, m=3.0)))
    ok(book.apply(bid("r2", "r4:0", seq=2, m=2.0)))
    ok(book.apply(bid("r3", "r4:0", m=1.0)))
    book.end_tick(0)
    assert formed(book.end_tick(1)) == {"r1:0": ["r2"], "r4:0": ["r3"]}


def test_a_supervisor_takes_up_to_max_explorers_best_first():
    book = make_book("r1 r2 r3 r4")
    ok(book.apply(proposal("r1", expiry=1, max_explorers=2)))
    for rid, m in (("r2", 1.0), ("r3", 3.0), ("r4", 2.0)):
        ok(book.apply(bid(rid, "r1:0", m=m)))
    events = book.end_tick(0)
    assert [(e.kind, e.members) for e in events] == [("formed", ["r3"]), ("joined", ["r3", "r4"])]
    assert book.coalition_of("r2") is None and book.coalitions["r1:0"].members == ["r3", "r4"]


# ---------------------------------------------------------------- purge (fig. 3.2)


def test_allocation_purges_every_bid_proposal_and_coalition_of_the_two_robots():
    book = make_book("r1 r2 r3 r4 r5 r6")
    # r2 already explores for r6.
    ok(book.apply(proposal("r6", expiry=1)))
    ok(book.apply(bid("r2", "r6:0")))
    book.end_tick(0)
    assert formed(book.end_tick(1)) == {"r6:0": ["r2"]}
    # New auctions: r1's closes first; r4's stays open.
    ok(book.apply(proposal("r1", seq=1, expiry=3)))
    ok(book.apply(proposal("r4", seq=1, expiry=9)))
    ok(book.apply(bid("r2", "r1:1", seq=1, m=5.0)))
    ok(book.apply(bid("r2", "r4:1", seq=2)))
    ok(book.apply(bid("r3", "r1:1", seq=1, m=1.0)))
    ok(book.apply(bid("r1", "r4:1", seq=2)))  # the supervisor of r1:1 bids elsewhere too
    ok(book.apply(bid("r3", "r4:1", seq=2)))
    book.end_tick(2)
    events = book.end_tick(3)
    assert [(e.kind, e.coalition_id) for e in events] == [("dissolved", "r6:0"), ("formed", "r1:1")]
    dissolved = events[0]
    assert dissolved.reason == "joined_another" and dissolved.cause == "r2" and dissolved.affected == ["r2", "r6"]
    assert sorted(book.coalitions) == ["r1:1"] and book.coalitions["r1:1"].members == ["r2"]
    assert sorted(book.auctions["r4:1"].bids) == ["r3"]  # r1's and r2's bids on r4's proposal are gone
    assert book.coalition_of("r3") is None and book.coalition_of("r6") is None


def test_an_explorers_own_proposal_is_withdrawn_and_its_bidders_told():
    book = make_book("r1 r2 r3")
    ok(book.apply(proposal("r1", expiry=1)))
    ok(book.apply(proposal("r2", expiry=9)))
    ok(book.apply(bid("r3", "r2:0", seq=1)))
    ok(book.apply(bid("r2", "r1:0", seq=1)))
    book.end_tick(0)
    events = book.end_tick(1)
    assert [(e.kind, e.coalition_id, e.reason, e.affected) for e in events] == [
        ("unfilled", "r2:0", "joined_another", ["r2", "r3"]), ("formed", "r1:0", "allocated", ["r1", "r2"])]
    reply = refused(book, bid("r3", "r2:0", seq=2), "expired")
    assert "joined_another" in reply.message


# ---------------------------------------------------------------- crowding (beyond the thesis)


def unfilled(events: list) -> dict[str, str]:
    return {e.coalition_id: e.reason for e in events if e.kind == "unfilled"}


def book_with_r2_exploring_for_r1(robots: str) -> CoalitionBook:
    """Tick 2 of a book in which coalition r1:0 (supervisor r1, explorer r2) explores the default area."""
    book = make_book(robots)
    ok(book.apply(proposal("r1", expiry=1)))
    ok(book.apply(bid("r2", "r1:0")))
    book.end_tick(0)
    assert formed(book.end_tick(1)) == {"r1:0": ["r2"]}
    return book


@pytest.mark.parametrize("at, crowded", [((3.5, 2.0), True), ((2.5, 3.62), True), ((3.62, 3.62), True),
                                         ((4.18, 2.5), False), ((2.5, 4.18), False), ((4.18, 4.18), False)])
def test_no_coalition_forms_on_an_area_that_another_coalition_explores(at, crowded):
    # Areas are 252 cells (5.04 m) on a side: centres closer than 0.3 of that (1.51 m) on both axes crowd each
    # other. Two local-map steps away (1.12 m) the partners' local maps overlap; three (1.68 m) they do not.
    book = book_with_r2_exploring_for_r1("r1 r2 r3 r4")
    ok(book.apply(proposal("r3", seq=1, expiry=3, at=at)))
    ok(book.apply(bid("r4", "r3:1")))
    events = book.end_tick(2) + book.end_tick(3)
    if crowded:
        assert unfilled(events) == {"r3:1": "crowded"} and book.coalition_of("r4") is None
        assert (book.summary().crowded, book.summary().unfilled) == (1, 1)
    else:
        assert formed(events) == {"r3:1": ["r4"]} and book.summary().crowded == 0


def test_of_two_auctions_on_one_area_the_fitter_forms_and_the_other_bidder_stays_free():
    book = make_book("r1 r2 r3 r4 r5")
    ok(book.apply(proposal("r1", expiry=1)))
    ok(book.apply(proposal("r3", expiry=1, at=(3.0, 3.0))))
    ok(book.apply(bid("r2", "r1:0", m=1.0)))
    ok(book.apply(bid("r4", "r3:0", m=2.0)))
    book.end_tick(0)
    events = book.end_tick(1)
    assert formed(events) == {"r3:0": ["r4"]} and unfilled(events) == {"r1:0": "crowded"}
    # r2 is free to take a coalition elsewhere.
    ok(book.apply(proposal("r5", seq=1, expiry=3, at=ELSEWHERE)))
    ok(book.apply(bid("r2", "r5:1", seq=1)))
    assert formed(book.end_tick(2) + book.end_tick(3)) == {"r5:1": ["r2"]}


def test_an_area_is_free_again_once_its_coalition_dissolves():
    book = book_with_r2_exploring_for_r1("r1 r2 r3 r4")
    ok(book.apply(LeaveRequest(rid="r1", seq=1, coalition_id="r1:0")))
    ok(book.apply(proposal("r3", seq=1, expiry=3)))
    ok(book.apply(bid("r4", "r3:1")))
    assert formed(book.end_tick(2) + book.end_tick(3)) == {"r3:1": ["r4"]}


def test_an_explorer_may_move_to_a_new_coalition_on_the_area_it_leaves():
    # r2 is r1's only explorer: joining r3 purges r1:0, so r1:0 does not crowd r3's area.
    book = book_with_r2_exploring_for_r1("r1 r2 r3")
    ok(book.apply(proposal("r3", seq=1, expiry=3)))
    ok(book.apply(bid("r2", "r3:1", seq=1)))
    events = book.end_tick(2) + book.end_tick(3)
    assert formed(events) == {"r3:1": ["r2"]}
    assert [(e.kind, e.coalition_id) for e in events if e.kind == "dissolved"] == [("dissolved", "r1:0")]


# ---------------------------------------------------------------- closing


def test_an_auction_closes_when_every_other_live_robot_has_viewed_it():
    book = make_book("r1 r2 r3")
    ok(book.apply(proposal("r1", expiry=100)))
    assert [p.proposal_id for p in book.view("r2").proposals] == ["r1:0"]
    ok(book.apply(bid("r2", "r1:0")))
    assert book.end_tick(0) == []  # r3 has not looked yet
    book.view("r1")  # the supervisor's own view does not count
    assert book.end_tick(1) == []
    book.view("r3")
    assert formed(book.end_tick(2)) == {"r1:0": ["r2"]}
    assert book.closed["r1:0"] == (2, "all_viewed")


def test_running_free_a_view_gets_one_tick_of_grace_before_the_auction_closes():
    book = make_book("r1 r2", grace=1)
    ok(book.apply(proposal("r1", expiry=100)))
    book.view("r2")
    assert book.end_tick(0) == []  # r2 viewed during tick 0: its bid may still come
    ok(book.apply(bid("r2", "r1:0")))
    assert formed(book.end_tick(1)) == {"r1:0": ["r2"]}


def test_a_robot_that_is_gone_need_not_view():
    book = make_book("r1 r2 r3")
    ok(book.apply(proposal("r1", expiry=100)))
    book.view("r2")
    ok(book.apply(bid("r2", "r1:0")))
    assert book.end_tick(0) == []
    book.robot_gone("r3")
    assert formed(book.end_tick(1)) == {"r1:0": ["r2"]}


def test_an_auction_without_bids_expires_unfilled_and_late_bids_are_refused():
    book = make_book()
    ok(book.apply(proposal("r1", expiry=2)))
    assert book.end_tick(0) == [] and book.end_tick(1) == []
    (event,) = book.end_tick(2)
    assert (event.kind, event.reason, event.affected) == ("unfilled", "expired", ["r1"])
    assert book.auctions == {}
    reply = refused(book, bid("r2", "r1:0"), "expired")
    assert "ended at tick 2" in reply.message
    # Resending the old proposal does not reopen it; a new seq does.
    ok(book.apply(proposal("r1", seq=0, expiry=9)))
    assert book.auctions == {}
    ok(book.apply(proposal("r1", seq=1, expiry=9)))
    assert sorted(book.auctions) == ["r1:1"]


# ---------------------------------------------------------------- dissolution


def _coalition(book: CoalitionBook, sup: str, explorers: list[str]) -> str:
    ok(book.apply(proposal(sup, seq=7, expiry=book.tick + 1, max_explorers=len(explorers))))
    for rid in explorers:
        ok(book.apply(bid(rid, f"{sup}:7", seq=7)))
    book.end_tick(book.tick)
    book.end_tick(book.tick)
    assert book.coalitions[f"{sup}:7"].members == sorted(explorers)
    return f"{sup}:7"


def test_a_supervisor_leaving_dissolves_its_coalition():
    book = make_book()
    cid = _coalition(book, "r1", ["r2", "r3"])
    (event,) = ok(book.apply(LeaveRequest(rid="r1", seq=8, coalition_id=cid)))
    assert (event.kind, event.reason, event.affected) == ("dissolved", "supervisor_left", ["r1", "r2", "r3"])
    assert book.coalitions == {} and book.coalition_of("r2") is None


def test_explorers_leave_one_by_one_and_the_last_one_dissolves_it():
    book = make_book()
    cid = _coalition(book, "r1", ["r2", "r3"])
    (event,) = ok(book.apply(LeaveRequest(rid="r3", seq=8, coalition_id=cid)))
    assert (event.kind, event.members, event.affected) == ("left", ["r2"], ["r1", "r2", "r3"])
    assert book.coalition_of("r1").members == ["r2"]
    (event,) = ok(book.apply(LeaveRequest(rid="r2", seq=9, coalition_id=cid)))
    assert (event.kind, event.reason, event.affected) == ("dissolved", "explorer_left", ["r1", "r2"])
    assert book.coalitions == {}


def test_a_robot_gone_dissolves_its_coalitions_and_drops_its_proposals_and_bids():
    book = make_book("r1 r2 r3 r4")
    cid = _coalition(book, "r1", ["r2"])
    ok(book.apply(proposal("r3", seq=1, expiry=book.tick + 5)))
    ok(book.apply(bid("r2", "r3:1", seq=10)))
    ok(book.apply(bid("r4", "r3:1", seq=10)))
    events = book.robot_gone("r2")
    assert [(e.kind, e.coalition_id, e.reason, e.cause) for e in events] == [
        ("dissolved", cid, "robot_gone", "r2")]
    assert "r1" in events[0].affected and sorted(book.auctions["r3:1"].bids) == ["r4"]
    events = book.robot_gone("r3")
    assert [(e.kind, e.coalition_id, e.affected) for e in events] == [("unfilled", "r3:1", ["r3", "r4"])]
    refused(book, bid("r3", "r1:0", seq=11), "not_alive")


# ---------------------------------------------------------------- bad input and resends


def test_every_kind_of_bad_request_is_refused_and_changes_nothing():
    book = make_book("r1 r2 r3 r4")
    cid = _coalition(book, "r1", ["r2"])
    ok(book.apply(proposal("r3", seq=1, expiry=book.tick + 5)))
    ok(book.apply(bid("r4", "r3:1", seq=1)))
    assert refused(book, bid("r9", "r3:1"), "not_alive").field == "bidder"
    assert refused(book, bid("r3", "r3:1", seq=2), "own_proposal").field == "bidder"
    assert refused(book, bid("r4", "r7:0", seq=2), "unknown_proposal").field == "proposal_id"
    assert refused(book, bid("r4", "r3:1", seq=3, value=0.9), "already_bid").field == "bidder"
    assert refused(book, proposal("r2", seq=3), "in_coalition").field == "supervisor"
    assert refused(book, proposal("r1", seq=3), "in_coalition").field == "supervisor"
    assert refused(book, proposal("r3", seq=2), "already_proposed").field == "supervisor"
    assert refused(book, proposal("r4", seq=2, expiry=book.tick), "expired").field == "expiry_tick"
    reply = refused(book, proposal("r4", seq=2, rule="vickrey"), "unknown_rule")
    assert reply.field == "allocation_rule" and "first_price_sealed_bid" in reply.message
    assert refused(book, proposal("r9", seq=2), "not_alive").field == "supervisor"
    assert refused(book, LeaveRequest(rid="r4", seq=4, coalition_id=cid), "not_member").field == "rid"
    assert refused(book, LeaveRequest(rid="r4", seq=4, coalition_id="r8:0"), "not_member").field == "coalition_id"
    assert book.summary().refused == {"already_bid": 1, "already_proposed": 1, "expired": 1, "in_coalition": 2,
                                      "not_alive": 2, "not_member": 2, "own_proposal": 1, "unknown_proposal": 1,
                                      "unknown_rule": 1}


def test_a_resend_gets_the_original_receipt_and_counts_once():
    book = make_book()
    ok(book.apply(proposal("r1")))
    first, _ = book.apply(bid("r2", "r1:0", seq=4, value=0.3))
    again, _ = book.apply(bid("r2", "r1:0", seq=4, value=0.3))
    assert again == first and book.summary().bids == 1
    assert book.auctions["r1:0"].bids["r2"].value == 0.3


def test_staging_refuses_what_an_earlier_request_of_the_same_tick_rules_out():
    book = make_book()
    ok(book.apply(proposal("r1", seq=0)))
    staged = [proposal("r2", seq=1), bid("r3", "r1:0", seq=1)]
    assert book.admit(proposal("r2", seq=2), staged).code == "already_proposed"
    assert book.admit(bid("r3", "r1:0", seq=2, value=0.9), staged).code == "already_bid"
    assert book.admit(bid("r2", "r1:0", seq=3), staged) is None
    assert book.summary().refused == {"already_bid": 1, "already_proposed": 1}


def test_the_allocation_does_not_depend_on_the_order_bids_arrived_in():
    proposals = [proposal("r1", seq=1, expiry=3), proposal("r3", seq=1, expiry=3, at=ELSEWHERE)]
    bids = [bid("r2", "r1:1", seq=2, m=2.0), bid("r4", "r1:1", seq=2, m=2.0), bid("r4", "r3:1", seq=3),
            bid("r2", "r3:1", seq=3)]
    digests = set()
    rng = np.random.default_rng(0)
    for _ in range(6):
        book = make_book("r1 r2 r3 r4")
        events = []
        for tick, arrived in enumerate((proposals, bids)):
            for request in rng.permutation(np.array(arrived, dtype=object)):
                ok(book.apply(request))
            events += book.end_tick(tick)
        events += book.end_tick(2) + book.end_tick(3)
        digests.add(book.digest())
        # r2 and r4 tie on r1:1 (same fitness, same bid): the smaller id wins it, r4 gets r3:1.
        assert formed(events) == {"r1:1": ["r2"], "r3:1": ["r4"]}
    assert len(digests) == 1
