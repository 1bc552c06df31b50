"""Shared fixtures: a real Zenoh router on loopback, Bus objects connected to it.

Nothing here is mocked: ``zenoh_router`` opens a router-mode session in the
test process on a free 127.0.0.1 TCP port (multicast scouting off, as every
config helper sets it), ``open_bus`` opens client Buses to it, and both close
what they opened when the test ends. ``wait_routed`` waits, on a Zenoh
matching listener, until the router can route to a subscriber or queryable
just declared elsewhere, so tests never sleep for declarations to propagate.
``local_network`` / ``open_local_bus`` give in-process buses instead (no router, the
same codec and errors): the place for tests of an actor's logic.
"""

from __future__ import annotations

import asyncio
import itertools
import os
import signal
import threading
from collections.abc import AsyncIterator, Awaitable, Callable, Iterator
from typing import Literal

import pytest
import zenoh

from agora.agents.runtime.ports import free_loopback_endpoint
from agora.agents.runtime.bus import Bus
from agora.agents.runtime.local_bus import LocalBus, LocalNetwork
from agora.agents.runtime.zenoh_config import client_config, router_config

_missions = itertools.count(1)

TIMEOUT_SCALE = float(os.environ.get("AGORA_TEST_TIMEOUT_SCALE", "2"))
"""Every test's pytest-timeout is multiplied by this: the figures in the tests are what an
idle 2-core machine needs with room to spare, and a machine busy with other work needs more.
Set AGORA_TEST_TIMEOUT_SCALE=1 to hold a change to the written budgets."""


TIMEOUT_REPEAT_S = 10.0
"""After a test's timeout, it is raised again this often until the test has ended (see below)."""


@pytest.hookimpl(tryfirst=True)
def pytest_timeout_set_timer(item: pytest.Item, settings: object) -> bool | None:
    """pytest-timeout's signal method, raised again every TIMEOUT_REPEAT_S until the test ends.

    The timeout is an exception raised wherever the main thread is when SIGALRM comes. In a
    test on an asyncio loop that is usually inside some actor's task or callback, where asyncio
    catches it (a task ends with it, a callback's is logged), and the test itself waits on
    forever for the actor it killed: a whole mission that overran its timeout on a busy machine
    then hung the suite (idle, for good). Raised again, it reaches the test's own frame once
    the loop is idle, and the test fails as it should.
    """
    if getattr(settings, "method", None) != "signal" or threading.current_thread() is not threading.main_thread():
        return None
    timeout_s = float(getattr(settings, "timeout", 0) or 0)
    if timeout_s <= 0:
        return None
    fired: list[bool] = []

    def handler(_signum: int, _frame: object) -> None:
        __tracebackhide__ = True
        if not fired:
            fired.append(True)
            import pytest_timeout

            pytest_timeout.timeout_sigalrm(item, settings)  # dumps the stacks, then fails
        pytest.fail(f"Timeout (>{timeout_s}s) from pytest-timeout, raised again")

    def cancel() -> None:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, signal.SIG_DFL)

    item.cancel_timeout = cancel  # type: ignore[attr-defined]  # what pytest-timeout's cancel hook calls
    signal.signal(signal.SIGALRM, handler)
    signal.setitimer(signal.ITIMER_REAL, timeout_s, TIMEOUT_REPEAT_S)
    return True


def scaled_s(seconds: float) -> float:
    """A test's own deadline for one wait, scaled as its pytest timeout is (a busy machine needs more)."""
    return seconds * TIMEOUT_SCALE


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    default_s = float(config.getini("timeout") or 0)
    for item in items:
        marker = item.get_closest_marker("timeout")
        written_s = float(marker.args[0]) if marker and marker.args else default_s
        if written_s > 0:
            item.add_marker(pytest.mark.timeout(written_s * TIMEOUT_SCALE), append=False)


@pytest.fixture
def zenoh_router() -> Iterator[str]:
    """A router session listening on loopback; yields its endpoint, closes it afterwards."""
    endpoint = free_loopback_endpoint()
    conf = router_config(endpoint)
    # A router waits scouting/delay (500 ms) at open for peers to show up; with
    # multicast off there are none to wait for, and 0.5 s per test adds up.
    conf.insert_json5("scouting/delay", "0")
    router = zenoh.open(conf)
    try:
        yield endpoint
    finally:
        router.close()


@pytest.fixture
def mission() -> str:
    """A mission name of this test's own, so keys never meet another test's."""
    return f"t{next(_missions)}"


@pytest.fixture
async def open_bus(zenoh_router: str, mission: str) -> AsyncIterator[Callable[..., Bus]]:
    """``open_bus(name)`` opens a client Bus to the router; every one is closed at teardown."""
    buses: list[Bus] = []

    def factory(name: str = "") -> Bus:
        bus = Bus.open(client_config(zenoh_router), mission=mission, name=name)
        buses.append(bus)
        return bus

    try:
        yield factory
    finally:
        for bus in buses:
            bus.close()


@pytest.fixture
async def local_network() -> AsyncIterator[LocalNetwork]:
    """An in-process network (no router): the place for tests of an actor's logic.

    Every bus opened on it is closed at teardown (:mod:`agora.agents.runtime.local_bus`).
    """
    network = LocalNetwork()
    try:
        yield network
    finally:
        network.close()


@pytest.fixture
async def open_local_bus(local_network: LocalNetwork, mission: str) -> Callable[..., LocalBus]:
    """``open_local_bus(name)`` opens a LocalBus on this test's network and mission."""

    def factory(name: str = "") -> LocalBus:
        return local_network.bus(mission=mission, name=name)

    return factory


@pytest.fixture
async def asyncio_debug() -> AsyncIterator[None]:
    """Asyncio debug mode for the test's loop (debug mode is on in tests).

    In debug mode a loop method called from a Zenoh thread instead of through
    ``call_soon_threadsafe`` raises, so a bridge that skipped it fails loudly.
    """
    loop = asyncio.get_running_loop()
    previous = loop.get_debug()
    loop.set_debug(True)
    try:
        yield
    finally:
        loop.set_debug(previous)


RouteKind = Literal["subscriber", "queryable"]


@pytest.fixture
def wait_routed() -> Callable[..., Awaitable[None]]:
    """``await wait_routed(bus, suffix, kind)``: the router knows a matching subscriber/queryable.

    ``bus`` may also be a plain ``zenoh.Session`` (then ``suffix`` is the full
    key). A client learns of remote entities from its router, so once this
    session sees a match, anything it sends through the router reaches them.
    """

    async def wait(bus: Bus | zenoh.Session, suffix: str, kind: RouteKind, *, timeout_s: float = 5.0) -> None:
        loop = asyncio.get_running_loop()
        matched = asyncio.Event()
        session, key = (bus.session, bus.key(suffix)) if isinstance(bus, Bus) else (bus, suffix)
        entity = session.declare_publisher(key) if kind == "subscriber" else session.declare_querier(key)
        try:
            listener = entity.declare_matching_listener(
                lambda status: status.matching and loop.call_soon_threadsafe(matched.set))
            try:
                if entity.matching_status.matching:
                    matched.set()
                await asyncio.wait_for(matched.wait(), timeout_s)
            finally:
                listener.undeclare()
        finally:
            entity.undeclare()

    return wait
