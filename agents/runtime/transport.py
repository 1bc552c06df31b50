"""What an actor needs from the mesh: the :class:`Bus` protocol and its typed errors.

Actors talk only through a bus (docs/architecture.md, the shape): publish and
subscribe, ask a queryable and serve one, hold a liveliness token and watch
others'. Two buses implement this protocol: :class:`~agora.agents.runtime.bus.ZenohBus`
over one Zenoh session (what every deployment runs), and
:class:`~agora.agents.runtime.local_bus.LocalBus`, in one process with no router,
for unit tests of an actor's logic. Both encode and decode every message through
the codec (:mod:`agora.schemas`) and answer a request the same way: the decoded
reply, or :class:`RemoteError` (the responder's typed error), :class:`NoResponder`
(nobody serves the key) or :class:`AskTimeout`.
"""

from __future__ import annotations

import asyncio
from collections import Counter
from collections.abc import Awaitable, Callable
from typing import Any, Protocol, TypeVar

from agora.agents.runtime.budget import DEFAULT_BUDGET, Budget, Gate
from agora.agents.runtime.identity import SenderField
from agora.schemas.common import ErrorReply

T = TypeVar("T")

SampleHandler = Callable[[str, Any], Awaitable[None] | None]
QueryHandler = Callable[[str, Any], Awaitable[Any]]
LivelinessHandler = Callable[[str, bool], Awaitable[None] | None]
Work = Callable[[], Awaitable[None] | None]
Dispatch = Callable[[Work], bool]


class BusError(Exception):
    """Base of every failed request."""


class AskTimeout(BusError):
    """No answer before the deadline."""


class NoResponder(BusError):
    """Nobody answered: no queryable serves the key (or it went away)."""


class RemoteError(BusError):
    """The responder refused the request with a typed error."""

    def __init__(self, error: ErrorReply) -> None:
        super().__init__(f"{error.code}: {error.message}")
        self.error = error


class Bus(Protocol):
    """One actor's connection to the mesh, scoped to a mission's key prefix.

    Keys are given as suffixes after ``agora/{mission}/`` (:mod:`keys`); handlers get
    the suffix of the key a message came on. Handler work runs through
    :attr:`dispatch` (an actor's bounded mailbox) when it is set.
    """

    mission: str
    prefix: str
    name: str
    loop: asyncio.AbstractEventLoop
    dispatch: Dispatch | None
    bad_payloads: int
    """Samples, queries and replies that failed validation."""
    messages_in: int
    """Samples and queries handed to this bus's handlers."""
    messages_out: int
    """Samples published, queries asked and replies sent."""
    forged: int
    """Payloads refused or dropped because they named another robot than their key."""
    errors: Counter[str]
    """Failures while handling one message, by exception type."""
    gates: dict[str, Gate]
    """The admission gate of each queryable, by suffix."""
    mailbox_busy: int
    """Queries refused because the owner's mailbox was full."""

    @property
    def closed(self) -> bool: ...

    @property
    def busy_replies(self) -> int:
        """Queries answered ``busy``: over a budget, or a full mailbox."""
        ...

    def key(self, suffix: str) -> str: ...

    def suffix(self, key: str) -> str: ...

    def close(self) -> None:
        """Undeclare everything, drop the tokens and disconnect (idempotent)."""
        ...

    async def __aenter__(self) -> Bus: ...

    async def __aexit__(self, *exc: object) -> None: ...

    def publish(self, suffix: str, msg: Any) -> None: ...

    def subscribe(self, suffix: str, handler: SampleHandler, *, expected: type | None = None,
                  sender: SenderField | None = None) -> None: ...

    def queryable(self, suffix: str, handler: QueryHandler, *, expected: type | None = None,
                  sender: SenderField | None = None, client_chunk: int | None = None,
                  budget: Budget = DEFAULT_BUDGET, in_place: bool = False) -> None: ...

    async def ask_all(self, suffix: str, msg: Any | None = None, *, timeout_s: float = 2.0,
                      expected: type | None = None) -> list[Any]: ...

    async def ask(self, suffix: str, msg: Any | None = None, *, expected: type[T], timeout_s: float = 2.0) -> T: ...

    def declare_token(self, suffix: str) -> None: ...

    def watch_liveliness(self, suffix: str, handler: LivelinessHandler, *, in_place: bool = False) -> None: ...

    async def alive(self, suffix: str, *, timeout_s: float = 1.0) -> list[str]: ...
