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
from collections.abc import Awaitable, Callable
from typing import Any

from agora.agents.runtime import keys
from agora.agents.runtime.bus import Bus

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
        bus.dispatch = self._dispatch
        if not bus.name:
            bus.name = f"{self.kind}/{actor_id}"

    # ------------------------------------------------------------ hooks

    async def on_start(self) -> None:
        """Declare subscriptions and queryables here."""

    async def on_stop(self) -> None:
        """Release what on_start took (the bus is closed after this)."""

    async def on_failure(self, exc: BaseException) -> None:
        """A mailbox item raised; the default logs and stops the actor."""
        log.error("%s/%s failed", self.kind, self.id, exc_info=exc)
        self.failure = exc
        self.stop()

    # ------------------------------------------------------------ messaging

    def _dispatch(self, work: Work) -> bool:
        try:
            self.mailbox.put_nowait((work, None))
            return True
        except asyncio.QueueFull:
            self.dropped += 1
            log.warning("%s/%s mailbox full: dropped an item", self.kind, self.id)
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

    def every(self, period_s: float, work: Work) -> None:
        """Queue ``work`` every ``period_s`` until the actor stops."""

        async def tick() -> None:
            while await self.sleep(period_s):
                self.tell(work)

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
