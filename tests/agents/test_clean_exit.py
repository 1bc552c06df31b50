"""Every Zenoh session is closed on every exit path; a process that hangs at exit is a bug.

Each test runs ``actor_process.py`` as a real process against the router in the
test process, waits for its "ready" line (a blocking readline in a thread,
bounded by a timeout), sees its liveliness token from here, ends it one way or
another and checks that it exits within 5 s with the expected code and that its
token disappears. A process that outlives its test is killed in teardown.
"""

from __future__ import annotations

import asyncio
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from agora.agents.runtime.bus import Bus
from agora.schemas.common import Ack
from tests.deploy.procs import zenoh_thread

pytestmark = [pytest.mark.slow, pytest.mark.timeout(30)]

SCRIPT = Path(__file__).with_name("actor_process.py")
REPO = Path(__file__).resolve().parents[2]
TOKEN = "alive/probe/p1"
READY_S = 15.0  # interpreter start plus imports, on a loaded 2-core machine
EXIT_S = 5.0
OpenBus = Callable[..., Bus]


class Child:
    """One actor_process.py subprocess, its stderr in a file."""

    def __init__(self, proc: subprocess.Popen[str], stderr_path: Path) -> None:
        self.proc = proc
        self.stderr_path = stderr_path

    @property
    def stderr(self) -> str:
        return self.stderr_path.read_text(encoding="utf-8", errors="replace")

    async def wait_ready(self) -> None:
        assert self.proc.stdout is not None
        try:
            line = await asyncio.wait_for(asyncio.to_thread(self.proc.stdout.readline), READY_S)
        except TimeoutError:
            pytest.fail(f"no 'ready' within {READY_S} s; stderr:\n{self.stderr}")
        assert line.strip() == "ready", f"expected 'ready', got {line!r}; stderr:\n{self.stderr}"

    def go(self) -> None:
        """Tell a --fail / --raise-main child to do its worst now."""
        assert self.proc.stdin is not None
        self.proc.stdin.write("go\n")
        self.proc.stdin.flush()

    async def wait_exit(self) -> tuple[int, float]:
        """The exit code and how long it took, failing if the process is still running after EXIT_S."""
        started = time.monotonic()
        try:
            code = await asyncio.to_thread(self.proc.wait, EXIT_S)
        except subprocess.TimeoutExpired:
            pytest.fail(f"the process hung at exit (still running after {EXIT_S} s); stderr:\n{self.stderr}")
        return code, time.monotonic() - started

    def assert_session_closed(self) -> None:
        """The child's own report at interpreter exit (the process has ended: read to EOF)."""
        assert self.proc.stdout is not None and self.proc.poll() is not None
        said = self.proc.stdout.read().split()
        assert " ".join(said[-2:]) == "session closed", f"stdout {said}; stderr:\n{self.stderr}"


@pytest.fixture
def spawn(zenoh_router: str, mission: str, tmp_path: Path) -> Iterator[Callable[..., Child]]:
    """``spawn(*flags)`` starts actor_process.py; whatever still runs at teardown is killed."""
    children: list[Child] = []

    def start(*flags: str) -> Child:
        stderr_path = tmp_path / f"child{len(children)}.stderr"
        env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")]))}
        with stderr_path.open("w", encoding="utf-8") as stderr:
            proc = subprocess.Popen([sys.executable, str(SCRIPT), zenoh_router, "--mission", mission, *flags],
                                    stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=stderr, text=True,
                                    cwd=REPO, env=env)
        child = Child(proc, stderr_path)
        children.append(child)
        return child

    try:
        yield start
    finally:
        for child in children:
            if child.proc.poll() is None:
                child.proc.kill()
                child.proc.wait(EXIT_S)
            for pipe in (child.proc.stdin, child.proc.stdout):
                if pipe is not None:
                    pipe.close()


class TokenWatch:
    """The liveliness events of the child's token, seen from the test process."""

    def __init__(self, bus: Bus) -> None:
        self.bus = bus
        self.events: list[bool] = []
        self._changed = asyncio.Event()
        bus.watch_liveliness("alive/probe/*", self._on_change)

    def _on_change(self, key: str, alive: bool) -> None:
        if key == TOKEN:
            self.events.append(alive)
            self._changed.set()

    async def wait_for(self, alive: bool, *, timeout_s: float = EXIT_S) -> None:
        async def until() -> None:
            while not self.events or self.events[-1] is not alive:
                self._changed.clear()
                await self._changed.wait()

        try:
            await asyncio.wait_for(until(), timeout_s)
        except TimeoutError:
            pytest.fail(f"token {TOKEN} never became {'alive' if alive else 'gone'}; events {self.events}")


async def _start_and_see(spawn: Callable[..., Child], open_bus: OpenBus, *flags: str) -> tuple[Child, TokenWatch]:
    watch = TokenWatch(open_bus("watcher"))
    child = spawn(*flags)
    await child.wait_ready()
    await watch.wait_for(True)
    # Asked from another bus: see test_bus.py on liveliness gets next to a history subscriber.
    assert await open_bus("looker").alive("alive/probe/*") == [TOKEN]
    return child, watch


async def test_sigint_stops_the_actor_cleanly_and_its_token_goes(spawn: Callable[..., Child],
                                                                   open_bus: OpenBus) -> None:
    child, watch = await _start_and_see(spawn, open_bus)
    # The token is declared after the queryable, on the same session: the router has both.
    asker = open_bus("asker")
    assert await asker.ask("ping", Ack(), expected=Ack, timeout_s=EXIT_S) == Ack(detail=str(child.proc.pid))

    child.proc.send_signal(signal.SIGINT)

    code, _ = await child.wait_exit()
    child.assert_session_closed()
    assert code == 0, child.stderr
    await watch.wait_for(False)
    assert watch.events == [True, False]
    assert "Traceback" not in child.stderr


async def test_an_interrupted_actor_still_closes_the_session(spawn: Callable[..., Child],
                                                            open_bus: OpenBus) -> None:
    # SIGINT cancels the actor's task (signals.interruptible, as in `agora run`): its finally closes the bus.
    child, watch = await _start_and_see(spawn, open_bus, "--interruptible")

    child.proc.send_signal(signal.SIGINT)

    code, _ = await child.wait_exit()
    child.assert_session_closed()
    assert code == 130, child.stderr
    await watch.wait_for(False)


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="needs Linux /proc to find Zenoh's threads")
@pytest.mark.parametrize(("flags", "expected_code"), [((), 0), (("--interruptible",), 130)])
async def test_a_sigint_the_kernel_hands_to_a_zenoh_thread_still_stops_the_process(
        spawn: Callable[..., Child], open_bus: OpenBus, flags: tuple[str, ...], expected_code: int) -> None:
    # Python runs signal handlers on the main thread only; asleep in epoll, it must be woken (signals.py).
    child, watch = await _start_and_see(spawn, open_bus, *flags)

    os.kill(zenoh_thread(child.proc.pid), signal.SIGINT)

    code, _ = await child.wait_exit()
    child.assert_session_closed()
    assert code == expected_code, child.stderr
    await watch.wait_for(False)


async def test_a_failing_work_item_ends_the_process_by_itself_with_an_error(spawn: Callable[..., Child],
                                                                             open_bus: OpenBus) -> None:
    child, watch = await _start_and_see(spawn, open_bus, "--fail")

    child.go()

    code, _ = await child.wait_exit()
    child.assert_session_closed()
    assert code == 1, child.stderr
    assert "told work item failed on purpose" in child.stderr
    await watch.wait_for(False)


async def test_an_exception_in_the_main_coroutine_ends_the_process_with_an_error(spawn: Callable[..., Child],
                                                                                  open_bus: OpenBus) -> None:
    child, watch = await _start_and_see(spawn, open_bus, "--raise-main")

    child.go()

    code, _ = await child.wait_exit()
    child.assert_session_closed()
    assert code != 0
    assert "main coroutine failed on purpose" in child.stderr
    await watch.wait_for(False)
