"""Round-trip cost of a Bus ``ask`` next to a bare ``zenoh.Session.get``.

One process, one router-mode session on a loopback port, every other session a
client of it (as in the embedded default, ``agora run``). Each method sends N
small requests, one at a time after a warm-up, and the table gives µs per
request:

- ``bare get``: ``zenoh.Session.get`` with its default blocking (FIFO) handler,
  to a bare queryable served by a thread that echoes the payload bytes;
- ``bus ask``: :meth:`Bus.ask` with an encoded ``Ack`` to a Bus queryable on
  another Bus, decoded and validated on both sides, bridged through asyncio;
- ``bus ask -> actor``: the same, the queryable owned by an Actor, so each
  request also passes through the actor's mailbox.

    .venv/bin/python bench/bus_ask.py [-n 2000] [--warmup 200]
"""

from __future__ import annotations

import argparse
import asyncio
import threading
import time
from collections.abc import Awaitable, Callable

import numpy as np
import zenoh

from agora.agents.runtime.ports import free_loopback_endpoint
from agora.agents.runtime.actor import Actor
from agora.agents.runtime.bus import Bus
from agora.agents.runtime.zenoh_config import client_config, router_config
from agora.schemas import encode
from agora.schemas.common import Ack

MISSION = "bench"
KEY = "bench/echo"
REQUEST = Ack(detail="ping")


def sample_us(n: int, warmup: int, once: Callable[[], object]) -> np.ndarray:
    for _ in range(warmup):
        once()
    out = np.empty(n)
    for i in range(n):
        started = time.perf_counter_ns()
        once()
        out[i] = (time.perf_counter_ns() - started) / 1e3
    return out


async def sample_us_async(n: int, warmup: int, once: Callable[[], Awaitable[object]]) -> np.ndarray:
    for _ in range(warmup):
        await once()
    out = np.empty(n)
    for i in range(n):
        started = time.perf_counter_ns()
        await once()
        out[i] = (time.perf_counter_ns() - started) / 1e3
    return out


def bare_get(endpoint: str, n: int, warmup: int) -> np.ndarray:
    payload = encode(REQUEST)
    with zenoh.open(client_config(endpoint)) as server, zenoh.open(client_config(endpoint)) as client:
        key = f"{MISSION}/{KEY}"
        queryable = server.declare_queryable(key)
        queries = queryable.handler  # the FIFO receiver, read by the thread, apart from the queryable

        def serve() -> None:
            while True:
                try:
                    query = queries.recv()
                except zenoh.ZError:  # disconnected: the queryable is gone, the run is over
                    return
                with query:
                    query.reply(query.key_expr, query.payload.to_bytes() if query.payload else b"")

        thread = threading.Thread(target=serve, name="bare-queryable", daemon=True)
        thread.start()
        querier_ready = client.declare_querier(key)
        while not querier_ready.matching_status.matching:  # declaration still propagating
            time.sleep(0.001)
        querier_ready.undeclare()

        def once() -> None:
            replies = [r for r in client.get(key, payload=payload, timeout=2.0) if r.ok is not None]
            if len(replies) != 1:
                raise RuntimeError(f"bare get: {len(replies)} replies")

        try:
            return sample_us(n, warmup, once)
        finally:
            queryable.undeclare()
            thread.join(2.0)


class EchoActor(Actor):
    kind = "bench"

    async def on_start(self) -> None:
        self.bus.queryable(KEY, _echo, expected=Ack)


async def _echo(key: str, request: Ack) -> Ack:
    return request


async def _until_routed(bus: Bus) -> None:
    querier = bus.session.declare_querier(bus.key(KEY))
    try:
        while not querier.matching_status.matching:  # declaration still propagating
            await asyncio.sleep(0.001)
    finally:
        querier.undeclare()


async def bus_ask(endpoint: str, n: int, warmup: int, *, actor: bool) -> np.ndarray:
    asker = Bus.open(client_config(endpoint), mission=MISSION, name="asker")
    server = Bus.open(client_config(endpoint), mission=MISSION, name="server")
    run: asyncio.Task[None] | None = None
    echo: EchoActor | None = None
    try:
        if actor:
            echo = EchoActor(server, "e1")
            run = asyncio.get_running_loop().create_task(echo.run())
            await asyncio.wait_for(echo.started.wait(), 5.0)
        else:
            server.queryable(KEY, _echo, expected=Ack)
        await _until_routed(asker)

        async def once() -> None:
            await asker.ask(KEY, REQUEST, expected=Ack, timeout_s=2.0)

        return await sample_us_async(n, warmup, once)
    finally:
        if echo is not None and run is not None:
            echo.stop()
            await run
        server.close()
        asker.close()


def row(name: str, samples: np.ndarray, base_mean: float) -> str:
    mean = float(samples.mean())
    p50, p95 = np.percentile(samples, [50, 95])
    return f"| {name:<18} | {len(samples):>5} | {mean:>8.1f} | {p50:>7.1f} | {p95:>7.1f} | {mean / base_mean:>13.2f} |"


def main(n: int, warmup: int) -> None:
    endpoint = free_loopback_endpoint()
    conf = router_config(endpoint)
    conf.insert_json5("scouting/delay", "0")  # no peers to wait for with multicast off
    with zenoh.open(conf):
        bare = bare_get(endpoint, n, warmup)
        ask = asyncio.run(bus_ask(endpoint, n, warmup, actor=False))
        ask_actor = asyncio.run(bus_ask(endpoint, n, warmup, actor=True))
    base = float(bare.mean())
    print(f"| {'method':<18} | {'N':>5} | {'mean µs':>8} | {'p50 µs':>7} | {'p95 µs':>7} | {'ratio to bare':>13} |")
    print(f"|{'-' * 20}|{'-' * 7}|{'-' * 10}|{'-' * 9}|{'-' * 9}|{'-' * 15}|")
    print(row("bare get", bare, base))
    print(row("bus ask", ask, base))
    print(row("bus ask -> actor", ask_actor, base))


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-n", type=int, default=2000, help="requests per method")
    parser.add_argument("--warmup", type=int, default=200, help="requests before timing starts")
    args = parser.parse_args()
    main(args.n, args.warmup)
