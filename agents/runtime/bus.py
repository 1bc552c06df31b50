"""A message bus over one Zenoh session, bridged into asyncio.

zenoh-python has no asyncio API: its callbacks run on Zenoh's threads. They
never block and never call Zenoh (except to refuse a query over budget); they
only hand the sample, query or reply to the owning loop with
``loop.call_soon_threadsafe``. Everything else (decoding, handlers, replies)
happens on the asyncio loop, in :class:`~agora.agents.runtime.bus_core.BusCore`,
which :class:`~agora.agents.runtime.local_bus.LocalBus` shares.

Every request has a deadline and a typed answer: :meth:`ZenohBus.ask` returns the
decoded reply, or raises :class:`RemoteError` (the responder's typed error),
:class:`NoResponder` (nobody serves the key) or :class:`AskTimeout`.
Actors take the :class:`~agora.agents.runtime.transport.Bus` protocol.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable
from typing import Any

import zenoh

from agora.agents.runtime.budget import DEFAULT_BUDGET, Budget, Gate, client_of
from agora.agents.runtime.bus_core import BusCore, RawReply, Serving, Subscription, end_of
from agora.agents.runtime.identity import SenderField
from agora.schemas import encode
from agora.agents.runtime.transport import (  # re-exported: the errors callers catch
    AskTimeout,
    BusError,
    LivelinessHandler,
    NoResponder,
    QueryHandler,
    RemoteError,
    SampleHandler,
)

__all__ = ["AskTimeout", "Bus", "BusError", "NoResponder", "RemoteError", "ZenohBus", "zenoh_reason"]

log = logging.getLogger(__name__)


class ZenohBus(BusCore):
    """One Zenoh session of one actor, scoped to a mission's key prefix."""

    def __init__(self, session: zenoh.Session, *, mission: str, loop: asyncio.AbstractEventLoop | None = None,
                 name: str = "") -> None:
        super().__init__(mission=mission, loop=loop or asyncio.get_running_loop(), name=name)
        self.session = session
        self._declared: list[Any] = []
        self._publishers: dict[str, zenoh.Publisher] = {}

    @classmethod
    def open(cls, conf: zenoh.Config, *, mission: str, name: str = "") -> ZenohBus:
        """Open a session; the caller must :meth:`close` it (or use ``async with``)."""
        return cls(zenoh.open(conf), mission=mission, name=name)

    async def __aenter__(self) -> ZenohBus:
        return self

    def close(self) -> None:
        """Undeclare everything and close the session (idempotent)."""
        if self._closed:
            return
        self._closed = True
        for entity in reversed(self._declared):
            try:
                entity.undeclare()
            except zenoh.ZError as exc:  # already gone with a dying session
                log.debug("undeclare failed: %s", exc)
        self._declared.clear()
        self._publishers.clear()
        self.session.close()

    def _hand_over(self, fn: Callable[..., Any], *args: Any) -> bool:
        """Called on Zenoh's threads: schedule ``fn`` on the loop and return (False if it is closed)."""
        if self._closed or self.loop.is_closed():
            return False
        try:
            self.loop.call_soon_threadsafe(fn, *args)
        except RuntimeError:  # the loop closed between the check and the call
            return False
        return True

    # ------------------------------------------------------------ pub/sub

    def publish(self, suffix: str, msg: Any) -> None:
        """Publish a message (fire and forget)."""
        if self._closed:
            return
        publisher = self._publishers.get(suffix)
        if publisher is None:
            publisher = self.session.declare_publisher(self.key(suffix))
            self._publishers[suffix] = publisher
            self._declared.append(publisher)
        publisher.put(encode(msg))
        self.messages_out += 1

    def subscribe(self, suffix: str, handler: SampleHandler, *, expected: type | None = None,
                  sender: SenderField | None = None) -> None:
        """Call ``handler(key_suffix, message)`` on the loop for every valid sample.

        sender: the payload field naming the robot that sent it; a sample whose robot
        differs from its key's (:mod:`identity`) is dropped and counted in :attr:`forged`.
        """
        sub = Subscription(handler, expected, sender)

        def on_sample(sample: zenoh.Sample) -> None:
            self._hand_over(self._deliver_sample, sub, str(sample.key_expr), sample.payload.to_bytes())

        self._declared.append(self.session.declare_subscriber(self.key(suffix), _direct(on_sample)))

    # ------------------------------------------------------------ queries

    def queryable(self, suffix: str, handler: QueryHandler, *, expected: type | None = None,
                  sender: SenderField | None = None, client_chunk: int | None = None,
                  budget: Budget = DEFAULT_BUDGET, in_place: bool = False) -> None:
        """Serve ``suffix``: ``await handler(key_suffix, request)`` returns the reply message.

        A payload that fails validation, or a handler raising :class:`SchemaError`
        or :class:`ValueError`, is answered with an :class:`ErrorReply` via
        ``reply_err``; the handler may also return an ErrorReply itself.

        sender: the payload field naming the asking robot; a request whose robot differs
        from its key's gets ``ErrorReply(code="forged")`` (:mod:`identity`), counted in
        :attr:`forged`, and never reaches the handler.

        Backpressure: ``client_chunk`` is the position, in the key relative to the
        mission, of the chunk that names the asking client (1 for
        ``coalitions/{rid}/bid``, 2 for ``map/sync/{rid}``); each client then has its
        own in-flight count and rate from ``budget``. Every query also counts against
        the queryable's total in flight. A query over budget is answered
        ``ErrorReply(code="busy")`` at once, on Zenoh's thread: it is never decoded,
        queued or seen by the loop.

        in_place: serve on the loop at once rather than through the owner's mailbox, for a
        handler that only reads (an actor's stats are answered while it is busy).
        """
        gate = self.gates[suffix] = Gate(budget)
        serving = Serving(handler, expected, sender, gate, in_place)

        def on_query(query: zenoh.Query) -> None:
            # On Zenoh's thread: a query over budget is answered here, and never reaches the loop.
            key = str(query.key_expr)
            client = client_of(self.suffix(key), client_chunk)
            pending = _ZenohQuery(query, key)
            if (reason := gate.admit(client)) is not None:
                self._refuse_busy(pending, reason)
                return
            payload = query.payload.to_bytes() if query.payload is not None else None
            if not self._hand_over(self._on_query, serving, pending, key, payload, client):
                gate.release(client)
                query.drop()

        self._declared.append(self.session.declare_queryable(self.key(suffix), _direct(on_query)))

    async def _query_raw(self, suffix: str, payload: bytes | None, *,
                         timeout_s: float) -> tuple[list[RawReply], bool]:
        future: asyncio.Future[None] = self.loop.create_future()
        replies: list[RawReply] = []
        timed_out: list[bool] = []

        def on_reply(reply: zenoh.Reply) -> None:
            if reply.ok is not None:
                self._hand_over(replies.append, (True, reply.ok.payload.to_bytes()))
            elif _is_timeout_marker(reply):
                self._hand_over(timed_out.append, True)
            elif reply.err is not None:
                self._hand_over(replies.append, (False, reply.err.payload.to_bytes()))

        finish = end_of(future)

        def on_done() -> None:
            self._hand_over(finish)

        self.session.get(self.key(suffix), _direct(on_reply, on_done),
                         payload=payload, timeout=timeout_s, target=zenoh.QueryTarget.ALL,
                         consolidation=zenoh.ConsolidationMode.NONE)
        try:
            await asyncio.wait_for(asyncio.shield(future), timeout_s + 1.0)
        except TimeoutError as exc:
            raise AskTimeout(f"{suffix}: no end of replies within {timeout_s} s") from exc
        return replies, bool(timed_out)

    # ------------------------------------------------------------ liveliness

    def declare_token(self, suffix: str) -> None:
        """Hold a liveliness token until the bus closes."""
        self._declared.append(self.session.liveliness().declare_token(self.key(suffix)))

    def watch_liveliness(self, suffix: str, handler: LivelinessHandler, *, in_place: bool = False) -> None:
        """``handler(key_suffix, alive)`` for tokens matching ``suffix``, current ones included.

        in_place: call a plain (non-async) handler on the loop at once rather than through the
        owner's mailbox, so it is heard while the owner is busy with a long mailbox item (a robot
        waiting on a worker must hear that the worker's token went).
        """

        def on_sample(sample: zenoh.Sample) -> None:
            self._hand_over(self._deliver_liveliness, handler, in_place, str(sample.key_expr),
                            sample.kind == zenoh.SampleKind.PUT)

        self._declared.append(self.session.liveliness().declare_subscriber(self.key(suffix), _direct(on_sample),
                                                                           history=True))

    async def alive(self, suffix: str, *, timeout_s: float = 1.0) -> list[str]:
        """The keys of the live tokens matching ``suffix`` right now."""
        future: asyncio.Future[None] = self.loop.create_future()
        found: list[str] = []

        def on_reply(reply: zenoh.Reply) -> None:
            if reply.ok is not None:
                self._hand_over(found.append, self.suffix(str(reply.ok.key_expr)))

        finish = end_of(future)

        def on_done() -> None:
            self._hand_over(finish)

        self.session.liveliness().get(self.key(suffix), _direct(on_reply, on_done),
                                      timeout=timeout_s)
        try:
            await asyncio.wait_for(asyncio.shield(future), timeout_s + 1.0)
        except TimeoutError as exc:
            raise AskTimeout(f"liveliness {suffix}: no answer within {timeout_s} s") from exc
        # A session asking about its own token hears of it twice (locally and via the router).
        return sorted(set(found))


Bus = ZenohBus
"""The name deploy, bench and older tests open the Zenoh bus by (``Bus.open(conf, ...)``).
Annotate an actor's bus with the protocol, :class:`agora.agents.runtime.transport.Bus`."""


class _ZenohQuery:
    """A zenoh.Query as :class:`~agora.agents.runtime.bus_core.PendingQuery`; a reply into a
    session that is going away is logged, not raised."""

    def __init__(self, query: zenoh.Query, key: str) -> None:
        self.query = query
        self.key = key

    def reply_ok(self, data: bytes) -> None:
        try:
            self.query.reply(self.query.key_expr, data)
        except zenoh.ZError as exc:
            log.debug("reply on %s failed: %s", self.key, exc)

    def reply_err(self, data: bytes) -> None:
        try:
            self.query.reply_err(data)
        except zenoh.ZError as exc:
            log.debug("error reply on %s failed: %s", self.key, exc)

    def drop(self) -> None:
        self.query.drop()


def zenoh_reason(exc: zenoh.ZError) -> str:
    """A Zenoh error in a person's words: without the source location Zenoh appends."""
    return str(exc).split("  at ")[0].strip()


def _direct(callback: Callable[[Any], None], drop: Callable[[], None] | None = None) -> zenoh.handlers.Callback:
    """A handler that runs ``callback`` on Zenoh's own thread.

    zenoh-python wraps a plain function with ``indirect=True``, which starts a
    Python thread per query. Every callback here only hands its item to the loop
    (``call_soon_threadsafe``), which never blocks, so it can run in place.
    """
    return zenoh.handlers.Callback(callback, drop, indirect=False)


def _is_timeout_marker(reply: zenoh.Reply) -> bool:
    """Zenoh ends a query that outlives its timeout with an error reply that no responder sent.

    It carries the bare string ``Timeout``: from the asking session itself (encoding
    zenoh/string) or relayed from a router that timed the query out too (zenoh/bytes),
    whichever comes first. A responder's ErrorReply is a msgpack map, never these bytes.
    """
    return reply.err is not None and reply.err.payload.to_bytes() == b"Timeout"
