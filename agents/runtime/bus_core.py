"""What every bus does the same way, whatever carries the bytes (docs/architecture.md, reliability).

:class:`BusCore` holds the counters, decodes and checks every sample and query
(codec, forged identity), runs handler work through the owner's mailbox, turns a
handler's failure into a typed :class:`ErrorReply`, and turns the raw replies of a
query into :meth:`ask`'s answer. A transport (:mod:`bus` over Zenoh,
:mod:`local_bus` in one process) only moves bytes: it supplies ``_query_raw`` and
hands samples, queries and liveliness changes to the ``_deliver_*`` / ``_on_query``
methods on the asyncio loop. So both transports give an actor the same errors,
refusals and counts.
"""

from __future__ import annotations

import asyncio
import logging
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol, TypeVar

from agora.agents.runtime import identity
from agora.agents.runtime.budget import Gate
from agora.agents.runtime.identity import SenderField
from agora.agents.runtime.transport import (
    AskTimeout,
    Dispatch,
    LivelinessHandler,
    NoResponder,
    QueryHandler,
    RemoteError,
    SampleHandler,
    Work,
)
from agora.agents.runtime import keys
from agora.schemas import SchemaError, decode, encode
from agora.schemas.common import ErrorReply

log = logging.getLogger(__name__)
T = TypeVar("T")

RawReply = tuple[bool, bytes]
"""One reply as it travelled: (True, reply bytes) or (False, error bytes)."""


class PendingQuery(Protocol):
    """A query a queryable is answering, as the transport carries it."""

    def reply_ok(self, data: bytes) -> None: ...

    def reply_err(self, data: bytes) -> None: ...

    def drop(self) -> None:
        """The responder is done with it (its asker may stop waiting for this responder)."""
        ...


@dataclass(frozen=True)
class Subscription:
    handler: SampleHandler
    expected: type | None
    sender: SenderField | None


@dataclass(frozen=True)
class Serving:
    """One declared queryable."""

    handler: QueryHandler
    expected: type | None
    sender: SenderField | None
    gate: Gate
    in_place: bool


class BusCore:
    """The transport-independent half of a bus (see the module docstring)."""

    _closed: bool

    def __init__(self, *, mission: str, loop: asyncio.AbstractEventLoop, name: str = "") -> None:
        self.prefix = keys.prefix(mission)
        self.mission = mission
        self.loop = loop
        self.name = name
        self._closed: bool = False
        self.bad_payloads = 0
        self.messages_in = 0
        """Samples and queries handed to this bus's handlers."""
        self.messages_out = 0
        """Samples published, queries asked and replies sent."""
        self.forged = 0
        """Payloads refused (queries) or dropped (samples) because they named another robot than their key."""
        self.errors: Counter[str] = Counter()
        """Failures while handling one message, by exception type (the handler's actor goes on)."""
        self.gates: dict[str, Gate] = {}
        """The admission gate of each queryable, by suffix (see :mod:`budget`)."""
        self.mailbox_busy = 0
        """Queries refused because the owner's mailbox was full."""
        self._serving: set[asyncio.Task[None]] = set()
        # Where handler work goes: an actor sets this to its bounded mailbox;
        # without one, each handler runs as its own task.
        self.dispatch: Dispatch | None = None

    def key(self, suffix: str) -> str:
        return f"{self.prefix}/{suffix}"

    def suffix(self, key: str) -> str:
        return key[len(self.prefix) + 1:] if key.startswith(self.prefix + "/") else key

    async def __aenter__(self) -> BusCore:
        return self

    async def __aexit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        raise NotImplementedError

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def busy_replies(self) -> int:
        """Queries answered ``busy``: over a client's or a queryable's budget, or a full mailbox."""
        return self.mailbox_busy + sum(gate.busy for gate in self.gates.values())

    def _spawn(self, work: Work) -> bool:
        """Run handler work through the owner's mailbox; False if it was full."""
        if self.dispatch is not None:
            return self.dispatch(work)
        result = work()
        if asyncio.iscoroutine(result):
            task = self.loop.create_task(result)
            task.add_done_callback(log_task_failure)
        return True

    # ------------------------------------------------------------ samples and liveliness (on the loop)

    def _deliver_sample(self, sub: Subscription, key: str, payload: bytes) -> None:
        if self._closed:
            return
        try:
            msg = decode(payload, sub.expected)
        except SchemaError as exc:
            self.bad_payloads += 1
            log.warning("%s: bad sample on %s: %s", self.name, key, exc)
            return
        if sub.sender is not None and (refusal := identity.forged(self.suffix(key), msg, sub.sender)) is not None:
            self.forged += 1
            log.warning("%s: dropped a forged sample: %s", self.name, refusal.message)
            return
        self.messages_in += 1
        self._spawn(lambda: sub.handler(self.suffix(key), msg))

    def _deliver_liveliness(self, handler: LivelinessHandler, in_place: bool, key: str, alive: bool) -> None:
        if self._closed:
            return
        if in_place:
            handler(self.suffix(key), alive)
        else:
            self._spawn(lambda: handler(self.suffix(key), alive))

    # ------------------------------------------------------------ serving queries

    async def _answer(self, serving: Serving, key: str, payload: bytes | None) -> Any:
        try:
            request = decode(payload or b"", serving.expected)
        except SchemaError as exc:
            self.bad_payloads += 1
            return ErrorReply(code="malformed", message=str(exc), field=exc.field)
        if serving.sender is not None and (
                refusal := identity.forged(self.suffix(key), request, serving.sender)) is not None:
            self.forged += 1
            return refusal
        try:
            reply = await serving.handler(self.suffix(key), request)
        except SchemaError as exc:
            return ErrorReply(code="malformed", message=str(exc), field=exc.field)
        except ValueError as exc:
            return ErrorReply(code="invalid", message=str(exc))
        except Exception as exc:  # noqa: BLE001 - a bug in a handler: the asker still gets an answer
            log.exception("%s: handler for %s failed", self.name, key)
            self.errors[type(exc).__name__] += 1
            return ErrorReply(code="internal", message=f"{type(exc).__name__}: {exc}")
        if reply is None:
            return ErrorReply(code="internal", message=f"the handler of {key} returned nothing")
        return reply

    async def _serve(self, serving: Serving, query: PendingQuery, key: str, payload: bytes | None,
                     client: str | None) -> None:
        try:
            reply = await self._answer(serving, key, payload)
            if self._closed:
                return
            if isinstance(reply, ErrorReply):
                query.reply_err(encode(reply))
            else:
                query.reply_ok(encode(reply))
            self.messages_out += 1
        finally:
            serving.gate.release(client)
            query.drop()

    def _refuse_busy(self, query: PendingQuery, reason: str) -> None:
        """Answer ``busy`` at once (an admission gate refused the query, or the mailbox is full)."""
        try:
            query.reply_err(encode(ErrorReply(code="busy", message=f"{self.name}: {reason}")))
        finally:
            query.drop()

    def _on_query(self, serving: Serving, query: PendingQuery, key: str, payload: bytes | None,
                  client: str | None) -> None:
        """On the loop: a query the gate admitted goes to its handler (through the mailbox unless in place)."""
        if self._closed:
            serving.gate.release(client)
            query.drop()
            return
        self.messages_in += 1
        if serving.in_place:
            task = self.loop.create_task(self._serve(serving, query, key, payload, client))
            self._serving.add(task)  # held until done: the loop keeps only weak references
            task.add_done_callback(self._serving.discard)
            task.add_done_callback(log_task_failure)
        elif not self._spawn(lambda: self._serve(serving, query, key, payload, client)):
            serving.gate.release(client)
            self.mailbox_busy += 1
            self._refuse_busy(query, "mailbox full")

    # ------------------------------------------------------------ asking

    async def _query_raw(self, suffix: str, payload: bytes | None, *,
                         timeout_s: float) -> tuple[list[RawReply], bool]:
        """The transport's half of a query: the raw replies, and whether the deadline cut it short."""
        raise NotImplementedError

    async def _query(self, suffix: str, msg: Any | None, *, timeout_s: float,
                     expected: type | None) -> tuple[list[Any], bool]:
        """The decoded replies, and whether the deadline cut the query short."""
        if self._closed:
            raise NoResponder(f"{self.name}: bus is closed")
        payload = encode(msg) if msg is not None else None
        self.messages_out += 1
        replies, timed_out = await self._query_raw(suffix, payload, timeout_s=timeout_s)
        out = []
        for ok, data in replies:
            try:
                out.append(decode(data, expected) if ok else decode(data, ErrorReply))
            except SchemaError as exc:
                self.bad_payloads += 1
                log.warning("%s: bad reply on %s: %s", self.name, suffix, exc)
        return out, timed_out

    async def ask_all(self, suffix: str, msg: Any | None = None, *, timeout_s: float = 2.0,
                      expected: type | None = None) -> list[Any]:
        """Query every responder of ``suffix``; return the decoded replies (ErrorReply for refusals).

        Replies that arrive before the deadline are returned; a late responder is left out.
        """
        replies, _ = await self._query(suffix, msg, timeout_s=timeout_s, expected=expected)
        return replies

    async def ask(self, suffix: str, msg: Any | None = None, *, expected: type[T], timeout_s: float = 2.0) -> T:
        """Query one responder and return its reply, or raise a :class:`BusError`."""
        replies, timed_out = await self._query(suffix, msg, timeout_s=timeout_s, expected=None)
        if not replies:
            if timed_out:
                raise AskTimeout(f"{suffix}: no reply within {timeout_s} s")
            raise NoResponder(f"{suffix}: no responder")
        reply = replies[0]
        if isinstance(reply, ErrorReply):
            raise RemoteError(reply)
        if not isinstance(reply, expected):
            raise RemoteError(ErrorReply(code="unexpected", message=f"expected {expected.__name__}, "
                                                                    f"got {type(reply).__name__}"))
        return reply


def log_task_failure(task: asyncio.Task[Any]) -> None:
    if not task.cancelled() and task.exception() is not None:
        log.error("bus handler failed", exc_info=task.exception())


def end_of(future: asyncio.Future[None]) -> Callable[[], None]:
    """A callback that resolves ``future`` once (for a transport's 'no more replies')."""

    def finish() -> None:
        if not future.done():
            future.set_result(None)

    return finish
