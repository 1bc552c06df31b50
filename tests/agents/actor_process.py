"""A real actor process for test_clean_exit.py: one Bus, one Actor, one way to end.

It connects a client Bus to ENDPOINT, runs an actor that serves ``ping`` (a
queryable answering ``Ack(detail=<pid>)``) and holds the liveliness token
``alive/probe/ID`` that every Actor declares, and prints ``ready`` on stdout
once the actor has started. Then, by mode:

  (default)             run until SIGINT, which stops the actor  -> exit 0
  --fail                a told work item raises after "go"       -> exit 1 (the actor's failure)
  --raise-main          the main coroutine raises after "go"     -> exit 1 (uncaught exception)
  --interruptible       the actor's task runs under signals.interruptible, as
                        `agora run` and sweep missions do: SIGINT cancels it
                        and raises KeyboardInterrupt             -> exit 130

Only ``Actor.run`` closes the session here, on purpose: the tests check that
the runtime does so on every path, so this script adds no safety net of its own.
At interpreter exit it prints ``session closed`` (or ``session OPEN``) on
stdout: an exiting process drops its TCP link either way, so the token
vanishing from the router alone would not tell a closed session from a leaked one.

``--fail`` and ``--raise-main`` wait for a ``go`` line on stdin after "ready",
so the test can first see the token (otherwise the process could be gone
before anyone looked).
"""

from __future__ import annotations

import argparse
import asyncio
import atexit
import os
import signal
import sys

from agora.agents.runtime.actor import Actor
from agora.agents.runtime.bus import Bus
from agora.agents.runtime.signals import EXIT_INTERRUPTED, interruptible
from agora.agents.runtime.zenoh_config import client_config
from agora.schemas.common import Ack

EXIT_CLEAN = 0
EXIT_FAILED = 1


class ProbeActor(Actor):
    kind = "probe"

    async def on_start(self) -> None:
        async def ping(key: str, request: Ack) -> Ack:
            return Ack(detail=str(os.getpid()))

        self.bus.queryable("ping", ping, expected=Ack)

    async def on_failure(self, exc: BaseException) -> None:
        # The default logs, counts and goes on; this probe stops instead, to show a failing
        # actor still ends its process cleanly.
        await super().on_failure(exc)
        self.failure = exc
        self.stop()


def _report_session(bus: Bus) -> None:
    print("session closed" if bus.session.is_closed() else "session OPEN", flush=True)


def _fail() -> None:
    raise RuntimeError("told work item failed on purpose")


async def main(endpoint: str, *, mission: str, actor_id: str, mode: str) -> int:
    bus = Bus.open(client_config(endpoint), mission=mission, name=f"probe/{actor_id}")
    atexit.register(_report_session, bus)
    actor = ProbeActor(bus, actor_id)
    if mode == "run":
        asyncio.get_running_loop().add_signal_handler(signal.SIGINT, actor.stop)
    run = asyncio.get_running_loop().create_task(actor.run())
    started = asyncio.get_running_loop().create_task(actor.started.wait())
    await asyncio.wait({run, started}, return_when=asyncio.FIRST_COMPLETED)
    if not actor.started.is_set():
        started.cancel()
        await run  # raises why on_start failed
        return EXIT_FAILED
    print("ready", flush=True)
    if mode in ("fail", "raise-main"):
        await asyncio.to_thread(sys.stdin.readline)  # "go"
    if mode == "fail":
        actor.tell(_fail)
    elif mode == "raise-main":
        raise RuntimeError("main coroutine failed on purpose after the actor started")
    await (interruptible(run) if mode == "interruptible" else run)
    if actor.failure is not None:
        print(f"actor failed: {actor.failure!r}", file=sys.stderr, flush=True)
        return EXIT_FAILED
    return EXIT_CLEAN


def cli(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("endpoint", help="router endpoint, e.g. tcp/127.0.0.1:7447")
    parser.add_argument("--mission", default="exit", help="mission name (key prefix)")
    parser.add_argument("--id", default="p1", help="actor id")
    modes = parser.add_mutually_exclusive_group()
    modes.add_argument("--fail", dest="mode", action="store_const", const="fail")
    modes.add_argument("--raise-main", dest="mode", action="store_const", const="raise-main")
    modes.add_argument("--interruptible", dest="mode", action="store_const", const="interruptible")
    parser.set_defaults(mode="run")
    args = parser.parse_args(argv)
    try:
        return asyncio.run(main(args.endpoint, mission=args.mission, actor_id=args.id, mode=args.mode))
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr, flush=True)
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(cli())
