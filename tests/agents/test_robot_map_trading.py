"""The robot's map trading (agents/robot/map_trading.py): submissions kept and resent, receipts, revenue."""

from __future__ import annotations

import dataclasses

from agora.agents.robot.map_trading import MapTrader
from agora.agents.robot.services import ServiceClient
from agora.agents.runtime import keys
from agora.agents.runtime.bus import AskTimeout, RemoteError
from agora.robot_core.behaviours.base import Handlers
from agora.schemas.common import ErrorReply
from agora.schemas.mapping import LocalMapSubmission, SubmissionReceipt
from tests.agents.robot_parts import ScriptedService, sensed_local_map

SUBMIT = keys.map_submit("r1")
INCARNATION = 7


def _trader(service: ScriptedService, *, handlers: Handlers | None = None) -> MapTrader:
    return MapTrader(ServiceClient(service, rid="r1", timeout_s=1.0), rid="r1", incarnation=INCARNATION, emax=40.0,
                     resend_after_ticks=5, handlers=handlers or Handlers())


def _accept(revenue: float, cells: int = 10):
    def receipt(submission: LocalMapSubmission) -> SubmissionReceipt:
        return SubmissionReceipt(rid="r1", seq=submission.seq, status="accepted", revenue=revenue,
                                 cells_accepted=cells, incarnation=submission.incarnation)
    return receipt


async def test_an_unreachable_aggregator_keeps_the_submission_and_it_is_resent_until_paid():
    service = ScriptedService()  # nobody answers at first
    trader = _trader(service)
    trader.submit(sensed_local_map((5, 5)))
    await trader.resend(tick=1)
    assert list(trader.unacked) == [0] and trader.revenue == 0.0
    service.answer(SUBMIT, AskTimeout("late"), _accept(12.5))
    await trader.resend(tick=2)  # due again at once: it was never delivered
    assert list(trader.unacked) == [0]
    await trader.resend(tick=3)
    assert trader.unacked == {} and trader.revenue == 12.5
    assert trader.sold_maps == [((5, 5), trader.submitted_fraction[0])] and trader.sold_maps[0][1] > 0.0
    assert trader.revenue_by_behaviour == {"LOCAL_AREA_EXPLORATION": 12.5}
    assert [s.incarnation for _, s in service.asked] == [INCARNATION] * 3


async def test_a_staged_submission_waits_its_turn_and_its_receipt_comes_by_sync():
    service = ScriptedService()
    trader = _trader(service)
    trader.submit(sensed_local_map((5, 5)))
    service.answer(SUBMIT, lambda s: SubmissionReceipt(rid="r1", seq=s.seq, status="staged",
                                                       incarnation=INCARNATION))
    await trader.resend(tick=10)
    await trader.resend(tick=14)  # sent at 10: not resent before 15
    assert len(service.asked) == 1 and list(trader.unacked) == [0]
    trader.take_receipt(SubmissionReceipt(rid="r1", seq=0, status="accepted", revenue=3.0, cells_accepted=2,
                                          incarnation=INCARNATION + 1))  # another run's: not ours
    assert trader.revenue == 0.0
    trader.take_receipt(SubmissionReceipt(rid="r1", seq=0, status="accepted", revenue=3.0, cells_accepted=2,
                                          incarnation=INCARNATION))
    assert trader.revenue == 3.0 and trader.unacked == {}


async def test_busy_holds_back_the_later_submissions_and_a_refusal_drops_only_its_own():
    service = ScriptedService()
    trader = _trader(service)
    for index in ((5, 5), (6, 5), (7, 5)):
        trader.submit(sensed_local_map(index))
    service.answer(SUBMIT, RemoteError(ErrorReply(code="busy", message="over budget")))
    await trader.resend(tick=1)
    assert len(service.asked) == 1 and sorted(trader.unacked) == [0, 1, 2]
    service.answer(SUBMIT, RemoteError(ErrorReply(code="unphysical", message="cells far from every scan")),
                   _accept(1.0), _accept(2.0))
    await trader.resend(tick=2)
    assert trader.unacked == {} and trader.revenue == 3.0
    assert trader.refused == {"unphysical": 1}


async def test_revenue_is_shared_out_by_the_profit_allocated_handlers():
    handlers = Handlers()

    def owe_half(allocation: dict[str, float], _index: tuple[int, int]) -> bool:
        allocation["LOCAL_AREA_EXPLORATION"] /= 2
        allocation["WIDE_AREA_EXPLORATION"] = allocation["LOCAL_AREA_EXPLORATION"]
        return False

    handlers.register("profit_allocated", owe_half)
    service = ScriptedService()
    service.answer(SUBMIT, _accept(10.0))
    trader = _trader(service, handlers=handlers)
    trader.submit(sensed_local_map())
    await trader.resend(tick=1)
    assert trader.revenue == 10.0
    assert trader.revenue_by_behaviour == {"LOCAL_AREA_EXPLORATION": 5.0, "WIDE_AREA_EXPLORATION": 5.0}


async def test_a_refused_update_is_offered_again_as_new_data():
    service = ScriptedService()
    trader = _trader(service)
    trader.submit(sensed_local_map())
    update = dataclasses.replace(trader.unacked[0][1], seq=1, updated=True)
    trader.unacked.clear()
    trader.queue_updates([update])
    assert trader.seq == 2 and trader.unacked[1][1].incarnation == INCARNATION
    service.answer(SUBMIT, lambda s: SubmissionReceipt(rid="r1", seq=s.seq, status="refused",
                                                       reason="nothing to replace", incarnation=INCARNATION),
                   _accept(4.0))
    await trader.resend(tick=1)
    assert list(trader.unacked) == [2]  # sent with the next round
    await trader.resend(tick=2)
    sent = [s for _, s in service.asked]
    assert [(s.seq, s.updated) for s in sent] == [(1, True), (2, False)] and trader.revenue == 4.0


async def test_a_map_with_nothing_within_emax_is_not_offered():
    trader = _trader(ScriptedService())
    trader.submit(sensed_local_map(error_cells2=50.0))
    assert trader.unacked == {} and trader.seq == 0
