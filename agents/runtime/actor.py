"""The actor base: lifecycle hooks, a bounded mailbox, tell/ask, timers.

After pykka and mode: an actor owns its state and its Zenoh session; all its
work (bus handlers, ``tell``, ``ask``, timers) runs one item at a time from a
bounded mailbox on the asyncio loop, so handlers never race each other.
``ask`` has a deadline and returns the handler's result or raises the handler's
exception at the caller; pending asks fail with :class:`ActorStopped` when the
actor stops; sleeps end early on stop. The session is closed on every exit path.
"""

from __future__ import annotations

import asyncio
import logging
import os
import socket
import time
from collections import Counter
from collections.abc import Awaitable, Callable
from importlib import metadata
from typing import Any

from agora.agents.runtime import keys
from agora.agents.runtime.transport import Bus
from agora.schemas.ops import ActorStats

log = logging.getLogger(__name__)
Work = Callable[[], Awaitable[Any] | Any]


class ActorStopped(Exception):
    """The actor stopped before it could answer."""


class Actor:
    """Subclass and override ``on_start`` / ``on_stop`` / ``on_failure``; call :meth:`run`."""

    kind = "actor"

    def __init__(self, bus: Bus, actor_id: str, *, mailbox_size: int = 1024) -> None:
        self.bus = bus
        self.id = actor_id
        self.mailbox: asyncio.Queue[tuple[Work, asyncio.Future[Any] | None]] = asyncio.Queue(mailbox_size)
        self.dropped = 0
        self._stopping = asyncio.Event()
        self._stopped = asyncio.Event()
        self.started = asyncio.Event()
        """Set once on_start has returned (queryables and subscriptions are declared)."""
        self._timers: list[asyncio.Task[None]] = []
        self.failure: BaseException | None = None
        """What stopped the actor, if something did (an override of on_failure may set it)."""
        self.last_failure: BaseException | None = None
        """The latest failure the actor went on after."""
        self.skipped: Counter[str] = Counter()
        """Timer periods skipped because the last run had not started yet (see :meth:`every`)."""
        self._started_s = time.monotonic()
        bus.dispatch = self._dispatch
        if not bus.name:
            bus.name = f"{self.kind}/{actor_id}"

    # ------------------------------------------------------------ hooks

    async def on_start(self) -> None:
        """Declare subscriptions and queryables here."""

    async def on_stop(self) -> None:
        """Release what on_start took (the bus is closed after this)."""

    def figures(self) -> dict[str, float]:
        """The kind's own figures for ``stats`` (a worker's served count, a robot's tick, ...)."""
        return {}

    def labels(self) -> dict[str, str]:
        """The kind's own words for ``stats`` (a robot's behaviour, the map hash, ...)."""
        return {}

    def stats(self) -> ActorStats:
        errors = dict(self.bus.errors)  # failures by exception type, the actor having gone on after each
        for kind, n in (("bad_payload", self.bus.bad_payloads), ("forged", self.bus.forged)):
            if n:
                errors[kind] = n
        return ActorStats(kind=self.kind, id=self.id, host=socket.gethostname(), pid=os.getpid(),
                          version=_version(), uptime_s=time.monotonic() - self._started_s,
                          messages_in=self.bus.messages_in, messages_out=self.bus.messages_out,
                          queue_depth=self.mailbox.qsize(), dropped=self.dropped, errors=errors,
                          figures=self.figures() | {f"skipped_{name}": float(n) for name, n in self.skipped.items()},
                          labels=self.labels())

    async def _answer_stats(self, _key: str, _request: object) -> ActorStats:
        return self.stats()

    async def on_failure(self, exc: BaseException) -> None:
        """A mailbox item raised. No actor dies of a peer's data: the default logs the cause,
        counts it by exception type (``bus.errors``), remembers the last one and goes on."""
        log.error("%s/%s: an item failed; going on", self.kind, self.id, exc_info=exc)
        self.bus.errors[type(exc).__name__] += 1
        self.last_failure = exc

    # ------------------------------------------------------------ messaging

    def _dispatch(self, work: Work) -> bool:
        try:
            self.mailbox.put_nowait((work, None))
            return True
        except asyncio.QueueFull:
            self.dropped += 1
            if self.dropped == 1:  # then counted in stats and the daemon's heartbeat, not a line each
                log.warning("%s/%s mailbox full: dropping items (counted in its stats)", self.kind, self.id)
            return False

    def tell(self, work: Work) -> bool:
        """Queue work, fire and forget; False if the mailbox is full or the actor stopping."""
        if self._stopping.is_set():
            return False
        return self._dispatch(work)

    async def ask(self, work: Work, *, timeout_s: float) -> Any:
        """Queue work and wait for its result (or exception) until the deadline."""
        if self._stopping.is_set():
            raise ActorStopped(f"{self.kind}/{self.id} is stopping")
        future: asyncio.Future[Any] = asyncio.get_running_loop().create_future()
        try:
            self.mailbox.put_nowait((work, future))
        except asyncio.QueueFull as exc:
            raise ActorStopped(f"{self.kind}/{self.id} mailbox full") from exc
        return await asyncio.wait_for(future, timeout_s)

    # ------------------------------------------------------------ timers

    @property
    def stopping(self) -> bool:
        return self._stopping.is_set()

    async def sleep(self, seconds: float) -> bool:
        """Sleep; return False early if the actor is stopping."""
        try:
            await asyncio.wait_for(self._stopping.wait(), seconds)
            return False
        except TimeoutError:
            return True

    def every(self, period_s: float, work: Work, *, name: str = "timer") -> None:
        """Queue ``work`` every ``period_s`` until the actor stops.

        A run still waiting in the mailbox is never queued again: a period that comes round before
        the last run started is skipped by design and counted (``skipped_{name}`` in the stats), so
        an actor slower than its period keeps up with the present instead of filling its mailbox.
        """
        queued = False

        async def run_once() -> Any:
            nonlocal queued
            queued = False
            result = work()
            if asyncio.iscoroutine(result) or isinstance(result, asyncio.Future):
                result = await result
            return result

        async def tick() -> None:
            nonlocal queued
            while await self.sleep(period_s):
                if queued:
                    self.skipped[name] += 1
                else:
                    queued = self.tell(run_once)

        self._timers.append(asyncio.get_running_loop().create_task(tick()))

    def stop(self) -> None:
        """Ask the actor to stop (idempotent, callable from any task)."""
        self._stopping.set()

    async def wait_stopped(self) -> None:
        await self._stopped.wait()

    # ------------------------------------------------------------ main loop

    async def run(self) -> None:
        """Start, process the mailbox until stopped, stop; the bus is closed on every path."""
        try:
            await self.on_start()
            self.bus.queryable(keys.stats(self.kind, self.id), self._answer_stats, in_place=True)
            # The token goes last: whoever sees it can rely on our keys being served.
            self.bus.declare_token(keys.alive(self.kind, self.id))
            self.started.set()
            await self._process()
        finally:
            self._stopping.set()
            for timer in self._timers:
                timer.cancel()
            try:
                await self.on_stop()
            finally:
                self._fail_pending()
                self.bus.close()
                self._stopped.set()

    async def _process(self) -> None:
        stop_wait = asyncio.get_running_loop().create_task(self._stopping.wait())
        try:
            while not self._stopping.is_set():
                get = asyncio.get_running_loop().create_task(self.mailbox.get())
                done, _ = await asyncio.wait({get, stop_wait}, return_when=asyncio.FIRST_COMPLETED)
                if get not in done:
                    get.cancel()
                    break
                work, future = get.result()
                await self._execute(work, future)
        finally:
            stop_wait.cancel()

    async def _execute(self, work: Work, future: asyncio.Future[Any] | None) -> None:
        try:
            result = work()
            if asyncio.iscoroutine(result) or isinstance(result, asyncio.Future):
                result = await result
        except asyncio.CancelledError:
            raise
        except Exception as exc:  # noqa: BLE001 - handed to the asker or to on_failure
            if future is not None:
                if not future.done():
                    future.set_exception(exc)
            else:
                await self.on_failure(exc)
            return
        if future is not None and not future.done():
            future.set_result(result)

    def _fail_pending(self) -> None:
        while not self.mailbox.empty():
            _, future = self.mailbox.get_nowait()
            if future is not None and not future.done():
                future.set_exception(ActorStopped(f"{self.kind}/{self.id} stopped"))


def _version() -> str:
    try:
        return metadata.version("agora")
    except metadata.PackageNotFoundError:  # run from a checkout that was never installed
        return "unknown"
