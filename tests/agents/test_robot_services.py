"""The robot's one way to ask a service (agents/robot/services.py): the failure as a value, one count, one log."""

from __future__ import annotations

import logging

from agora.agents.robot.services import Failure, ServiceClient, Unanswered
from agora.agents.runtime.bus import AskTimeout, NoResponder, RemoteError
from agora.schemas.common import Ack, ErrorReply
from tests.agents.robot_parts import ScriptedService


async def _ask(client: ServiceClient) -> Ack | Unanswered:
    return await client.ask("team_report", "team/report/r1", Ack(), expected=Ack, then="going on")


async def test_each_failure_is_told_apart_and_counted_by_service_and_kind():
    service = ScriptedService()
    service.answer("team/report/r1", NoResponder("gone"), AskTimeout("late"),
                   RemoteError(ErrorReply(code="busy", message="over budget")),
                   RemoteError(ErrorReply(code="forged", message="r2 on r1's key")),
                   RemoteError(ErrorReply(code="malformed", message="bad")), Ack())
    client = ServiceClient(service, rid="r1", timeout_s=1.0)
    outcomes = [await _ask(client) for _ in range(6)]
    assert [o.failure for o in outcomes[:5] if isinstance(o, Unanswered)] == [
        Failure.NO_RESPONDER, Failure.TIMEOUT, Failure.BUSY, Failure.FORGED, Failure.REFUSED]
    assert [o.final for o in outcomes[:5] if isinstance(o, Unanswered)] == [False, False, False, True, True]
    assert outcomes[4].code == "malformed" and outcomes[5] == Ack()
    assert client.figures() == {f"unanswered/team_report/{kind}": 1.0
                                for kind in ("busy", "forged", "no_responder", "refused", "timeout")}
    assert client.answered["team_report"] == 1


async def test_a_service_that_keeps_failing_is_logged_once_until_it_answers_again(caplog):
    service = ScriptedService()
    service.answer("team/report/r1", NoResponder("gone"), NoResponder("gone"), NoResponder("gone"), Ack(),
                   RemoteError(ErrorReply(code="invalid", message="no")))
    client = ServiceClient(service, rid="r1", timeout_s=1.0)
    with caplog.at_level(logging.DEBUG, logger="agora.agents.robot.services"):
        for _ in range(5):
            await _ask(client)
    levels = [(r.levelname, r.getMessage()) for r in caplog.records]
    assert [level for level, _ in levels] == ["INFO", "DEBUG", "DEBUG", "INFO", "WARNING"]
    assert "no_responder" in levels[0][1] and levels[0][1].endswith("; going on")
    assert "answers again" in levels[3][1] and "refused" in levels[4][1]
