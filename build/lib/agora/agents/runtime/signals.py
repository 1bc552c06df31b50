"""Stop signals (SIGINT, SIGTERM) that reach the process whichever thread the kernel hands them to.

The kernel delivers a signal sent to a process to any of its threads that does
not block it, and a process with a Zenoh session has many: Zenoh's runtime
threads and a Python thread per callback handler. CPython runs Python signal
handlers on the main thread only; a signal taken by another thread just sets a
flag, and a main thread asleep in ``epoll_wait`` or on a lock does not look at
it until something else wakes it. So ``asyncio.run``'s own Ctrl-C handling and
a ``signal.signal`` handler around ``threading.Event.wait()`` both hang when the
signal lands on a Zenoh thread (sent to the ``net-0`` thread on purpose: still
running 4 s later, every time).

``loop.add_signal_handler`` does not have this problem: it registers a wakeup
file descriptor that the C-level handler writes to from whichever thread took
the signal, and the loop is watching it. Every entry point that waits for a stop
signal therefore goes through this module.
"""

from __future__ import annotations

import asyncio
import signal
from collections.abc import Awaitable, Callable
from typing import TypeVar

T = TypeVar("T")
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
EXIT_INTERRUPTED = 130
"""The exit status of a command stopped by SIGINT or SIGTERM (128 + SIGINT, as shells report Ctrl-C)."""


def on_stop_signal(callback: Callable[[], object]) -> Callable[[], None]:
    """Call ``callback`` on the running loop when SIGINT or SIGTERM arrives; returns the undo."""
    loop = asyncio.get_running_loop()
    for sig in STOP_SIGNALS:
        loop.add_signal_handler(sig, callback)

    def remove() -> None:
        for sig in STOP_SIGNALS:
            loop.remove_signal_handler(sig)

    return remove


async def interruptible(work: Awaitable[T]) -> T:
    """Await ``work``; SIGINT or SIGTERM cancels it (its ``finally`` blocks run) and raises KeyboardInterrupt.

    Only the first signal cancels: a second one (Ctrl-C pressed again, or a sweep's parent passing on
    the stop to a worker the terminal signalled already) must not cut the closing of sessions short.
    """
    task = asyncio.ensure_future(work)

    def cancel_once() -> None:
        if not task.cancelling():
            task.cancel()

    remove = on_stop_signal(cancel_once)
    try:
        return await task
    except asyncio.CancelledError:
        raise KeyboardInterrupt from None
    finally:
        remove()


async def until_stop_signal(ready: Callable[[], object] | None = None) -> None:
    """Return once SIGINT or SIGTERM arrives; ``ready()`` is called once the handlers are in place.

    Announce "press Ctrl-C" from ``ready``: a signal sent on seeing the announcement is then never missed.
    """
    stop = asyncio.Event()
    remove = on_stop_signal(stop.set)
    try:
        if ready is not None:
            ready()
        await stop.wait()
    finally:
        remove()
