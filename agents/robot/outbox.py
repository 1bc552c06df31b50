"""What the robot's behaviours asked to tell others (they do no I/O themselves, 2.2.3).

Behaviours put ``(key, message)`` in ``RobotContext.outbox``: proposals, bids and
leave requests for the Coalition Arbiter, reports of unreachable areas for the Map
Aggregator. After deciding, the robot sends each on its own keys (a report's key
carries the robot's id: identity comes from the key) through its service client.
"""

from __future__ import annotations

from typing import Any

from agora.agents.robot.services import ServiceClient
from agora.agents.runtime import keys
from agora.schemas.coalition import Bid, CoalitionReceipt, LeaveRequest, Proposal
from agora.schemas.common import Ack
from agora.schemas.mapping import BlockedReport


def service_of(message: object) -> str:
    """The service a message goes to, for the client's log and counts."""
    if isinstance(message, Proposal):
        return "coalition_propose"
    if isinstance(message, Bid):
        return "coalition_bid"
    if isinstance(message, LeaveRequest):
        return "coalition_leave"
    if isinstance(message, BlockedReport):
        return "map_blocked"
    return "outbox"


async def send_outbox(client: ServiceClient, outbox: list[tuple[str, Any]], *, rid: str) -> None:
    """Send every message of ``outbox`` in order, then empty it; a failure is the client's to log."""
    for key, message in outbox:
        if isinstance(message, BlockedReport):  # robot_core names the queue; the key carries our id
            key = keys.map_blocked(rid)
        expected: type[Any] = CoalitionReceipt if isinstance(message, (Proposal, Bid, LeaveRequest)) else Ack
        await client.ask(service_of(message), key, message, expected=expected)
    outbox.clear()
