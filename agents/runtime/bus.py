"""A message bus over one Zenoh session, bridged into asyncio.

zenoh-python has no asyncio API: its callbacks run on Zenoh's threads. They
never block and never call Zenoh; they only hand the sample, query or reply to
the owning loop with ``loop.call_soon_threadsafe``. Everything else (decoding,
handlers, replies) happens on the asyncio loop.

Every request has a deadline and a typed answer: :meth:`Bus.ask` returns the
decoded reply, or raises :class:`RemoteError` (the responder's typed error),
:class:`NoResponder` (nobody serves the key) or :class:`AskTimeout`.
"""

from __future__ import annotations

import asyncio
import logging
from collections import Counter
from collections.abc import Awaitable, Callable
from typing import Any, TypeVar

import zenoh

from agora.agents.runtime import identity, keys
from agora.agents.runtime.budget import DEFAULT_BUDGET, Budget, Gate, client_of
from agora.agents.runtime.identity import SenderField
from agora.schemas import SchemaError, decode, encode
from agora.schemas.common import ErrorReply

log = logging.getLogger(__name__)
T = TypeVar("T")

SampleHandler = Callable[[str, Any], Awaitable[None] | None]
QueryHandler = Callable[[str, Any], Awaitable[Any]]
LivelinessHandler = Callable[[str, bool], Awaitable[None] | None]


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


class Bus:
    """One Zenoh session of one actor, scoped to a mission's key prefix."""

    def __init__(self, session: zenoh.Session, *, mission: str, loop: asyncio.AbstractEventLoop | None = None,
                 name: str = "") -> None:
        self.session = session
        self.prefix = keys.prefix(mission)
        self.mission = mission
        self.loop = loop or asyncio.get_running_loop()
        self.name = name
        self._declared: list[Any] = []
        self._closed = False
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
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._serving: set[asyncio.Task[None]] = set()
        # Where handler work goes: an actor sets this to its bounded mailbox;
        # without one, each handler runs as its own task.
        self.dispatch: Callable[[Callable[[], Awaitable[None] | None]], bool] | None = None

    @classmethod
    def open(cls, conf: zenoh.Config, *, mission: str, name: str = "") -> Bus:
        """Open a session; the caller must :meth:`close` it (or use ``async with``)."""
        return cls(zenoh.open(conf), mission=mission, name=name)

    def key(self, suffix: str) -> str:
        return f"{self.prefix}/{suffix}"

    def suffix(self, key: str) -> str:
        return key[len(self.prefix) + 1:] if key.startswith(self.prefix + "/") else key

    # ------------------------------------------------------------ lifecycle

    async def __aenter__(self) -> Bus:
        return self

    async def __aexit__(self, *exc: object) -> None:
        self.close()

    @property
    def closed(self) -> bool:
        return self._closed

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

    def _spawn(self, work: Callable[[], Awaitable[None] | None]) -> bool:
        """Run handler work through the owner's mailbox; False if it was full."""
        if self.dispatch is not None:
            return self.dispatch(work)
        result = work()
        if asyncio.iscoroutine(result):
            task = self.loop.create_task(result)
            task.add_done_callback(_log_task_failure)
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

        def on_loop(key: str, payload: bytes) -> None:
            try:
                msg = decode(payload, expected)
            except SchemaError as exc:
                self.bad_payloads += 1
                log.warning("%s: bad sample on %s: %s", self.name, key, exc)
                return
            if sender is not None and (refusal := identity.forged(self.suffix(key), msg, sender)) is not None:
                self.forged += 1
                log.warning("%s: dropped a forged sample: %s", self.name, refusal.message)
                return
            self.messages_in += 1
            self._spawn(lambda: handler(self.suffix(key), msg))

        def on_sample(sample: zenoh.Sample) -> None:
            self._hand_over(on_loop, str(sample.key_expr), sample.payload.to_bytes())

        self._declared.append(self.session.declare_subscriber(self.key(suffix), _direct(on_sample)))

    # ------------------------------------------------------------ queries

    @property
    def busy_replies(self) -> int:
        """Queries answered ``busy``: over a client's or a queryable's budget, or a full mailbox."""
        return self.mailbox_busy + sum(gate.busy for gate in self.gates.values())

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

        async def serve(query: zenoh.Query, key: str, payload: bytes | None, client: str | None) -> None:
            try:
                reply = await self._answer(key, payload, handler, expected=expected, sender=sender)
                if self._closed:
                    return
                if isinstance(reply, ErrorReply):
                    query.reply_err(encode(reply))
                else:
                    query.reply(query.key_expr, encode(reply))
                self.messages_out += 1
            except zenoh.ZError as exc:
                log.debug("%s: reply on %s failed: %s", self.name, key, exc)
            finally:
                gate.release(client)
                query.drop()

        def on_loop(query: zenoh.Query, key: str, payload: bytes | None, client: str | None) -> None:
            if self._closed:
                gate.release(client)
                query.drop()
                return
            self.messages_in += 1
            if in_place:
                task = self.loop.create_task(serve(query, key, payload, client))
                self._serving.add(task)  # held until done: the loop keeps only weak references
                task.add_done_callback(self._serving.discard)
                task.add_done_callback(_log_task_failure)
            elif not self._spawn(lambda: serve(query, key, payload, client)):
                gate.release(client)
                self.mailbox_busy += 1
                self._refuse_busy(query, key, "mailbox full")

        def on_query(query: zenoh.Query) -> None:
            # On Zenoh's thread: a query over budget is answered here, and never reaches the loop.
            key = str(query.key_expr)
            client = client_of(self.suffix(key), client_chunk)
            if (reason := gate.admit(client)) is not None:
                self._refuse_busy(query, key, reason)
                return
            payload = query.payload.to_bytes() if query.payload is not None else None
            if not self._hand_over(on_loop, query, key, payload, client):
                gate.release(client)
                query.drop()

        self._declared.append(self.session.declare_queryable(self.key(suffix), _direct(on_query)))

    async def _answer(self, key: str, payload: bytes | None, handler: QueryHandler, *, expected: type | None,
                      sender: SenderField | None) -> Any:
        """The reply to one query of a :meth:`queryable`: the handler's, or the ErrorReply saying why not."""
        try:
            request = decode(payload or b"", expected)
        except SchemaError as exc:
            self.bad_payloads += 1
            return ErrorReply(code="malformed", message=str(exc), field=exc.field)
        if sender is not None and (refusal := identity.forged(self.suffix(key), request, sender)) is not None:
            self.forged += 1
            return refusal
        try:
            reply = await handler(self.suffix(key), request)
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

    def _refuse_busy(self, query: zenoh.Query, key: str, reason: str) -> None:
        """Answer ``busy`` at once (on whichever thread has the query) and let the query go."""
        try:
            query.reply_err(encode(ErrorReply(code="busy", message=f"{self.name}: {reason}")))
        except zenoh.ZError as exc:
            log.debug("%s: busy reply on %s failed: %s", self.name, key, exc)
        finally:
            query.drop()

    async def ask_all(self, suffix: str, msg: Any | None = None, *, timeout_s: float = 2.0,
                      expected: type | None = None) -> list[Any]:
        """Query every responder of ``suffix``; return the decoded replies (ErrorReply for refusals).

        Replies that arrive before the deadline are returned; a late responder is left out.
        """
        replies, _ = await self._query(suffix, msg, timeout_s=timeout_s, expected=expected)
        return replies

    async def _query(self, suffix: str, msg: Any | None, *, timeout_s: float,
                     expected: type | None) -> tuple[list[Any], bool]:
        """The decoded replies, and whether the deadline cut the query short."""
        if self._closed:
            raise NoResponder(f"{self.name}: bus is closed")
        future: asyncio.Future[None] = self.loop.create_future()
        replies: list[tuple[bool, bytes]] = []
        timed_out: list[bool] = []

        def collect(ok: bool, payload: bytes) -> None:
            replies.append((ok, payload))

        def finish() -> None:
            if not future.done():
                future.set_result(None)

        def on_reply(reply: zenoh.Reply) -> None:
            if reply.ok is not None:
                self._hand_over(collect, True, reply.ok.payload.to_bytes())
            elif _is_timeout_marker(reply):
                self._hand_over(timed_out.append, True)
            else:
                self._hand_over(collect, False, reply.err.payload.to_bytes())

        def on_done() -> None:
            self._hand_over(finish)

        payload = encode(msg) if msg is not None else None
        self.messages_out += 1
        self.session.get(self.key(suffix), _direct(on_reply, on_done),
                         payload=payload, timeout=timeout_s, target=zenoh.QueryTarget.ALL,
                         consolidation=zenoh.ConsolidationMode.NONE)
        try:
            await asyncio.wait_for(asyncio.shield(future), timeout_s + 1.0)
        except TimeoutError as exc:
            raise AskTimeout(f"{suffix}: no end of replies within {timeout_s} s") from exc
        out = []
        for ok, data in replies:
            try:
                out.append(decode(data, expected) if ok else decode(data, ErrorReply))
            except SchemaError as exc:
                self.bad_payloads += 1
                log.warning("%s: bad reply on %s: %s", self.name, suffix, exc)
        return out, bool(timed_out)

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

        def on_loop(key: str, alive: bool) -> None:
            if in_place:
                handler(self.suffix(key), alive)
            else:
                self._spawn(lambda: handler(self.suffix(key), alive))

        def on_sample(sample: zenoh.Sample) -> None:
            self._hand_over(on_loop, str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)

        self._declared.append(self.session.liveliness().declare_subscriber(self.key(suffix), _direct(on_sample),
                                                                           history=True))

    async def alive(self, suffix: str, *, timeout_s: float = 1.0) -> list[str]:
        """The keys of the live tokens matching ``suffix`` right now."""
        future: asyncio.Future[None] = self.loop.create_future()
        found: list[str] = []

        def on_reply(reply: zenoh.Reply) -> None:
            if reply.ok is not None:
                self._hand_over(found.append, self.suffix(str(reply.ok.key_expr)))

        def on_done() -> None:
            self._hand_over(lambda: future.done() or future.set_result(None))

        self.session.liveliness().get(self.key(suffix), _direct(on_reply, on_done),
                                      timeout=timeout_s)
        try:
            await asyncio.wait_for(asyncio.shield(future), timeout_s + 1.0)
        except TimeoutError as exc:
            raise AskTimeout(f"liveliness {suffix}: no answer within {timeout_s} s") from exc
        # A session asking about its own token hears of it twice (locally and via the router).
        return sorted(set(found))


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


def _log_task_failure(task: asyncio.Task[Any]) -> None:
    if not task.cancelled() and task.exception() is not None:
        log.error("bus handler failed", exc_info=task.exception())
