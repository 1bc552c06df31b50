"""``agora status`` and ``agora top``: every live actor on the mesh and what it says of itself.

The list comes from liveliness (``alive/{kind}/{id}``: every actor holds a token),
then each actor is asked its ``stats/{kind}/{id}``, as ``ros2 node list`` and
``ros2 node info`` would. An actor that holds a token but does not answer in time
is listed with the reason.
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import json
import sys
from typing import Any

import zenoh

from agora.agents.runtime import keys
from agora.agents.runtime.bus import Bus, BusError, zenoh_reason
from agora.agents.runtime.signals import on_stop_signal
from agora.agents.runtime.zenoh_config import config_from_args
from agora.schemas.common import Ack
from agora.schemas.ops import ActorStats

DEFAULT_ROUTER = "tcp/127.0.0.1:7447"
"""Where ``agora router`` listens by default (deploy/zenoh/router.json5): asked when no --connect is given."""
KEY_FIGURES = {
    "robot": ("tick", "error_cells2", "revenue", "battery", "offloaded", "computed_locally"),
    "worker": ("served", "busy_s"),
    "map-aggregator": ("submissions", "accepted", "refused", "bad_requests"),
    "coalition-arbiter": ("coalitions", "formed", "dissolved"),
}
"""The figures of each kind that the table shows (``--json`` has them all)."""


@dataclasses.dataclass(frozen=True)
class ActorEntry:
    kind: str
    id: str
    stats: ActorStats | None
    problem: str = ""


async def survey(bus: Bus, *, timeout_s: float) -> list[ActorEntry]:
    """Every actor holding a token, with its stats (asked all at once)."""
    tokens = await bus.alive(keys.alive_all("*"), timeout_s=timeout_s)
    named = sorted({tuple(token.split("/")[1:3]) for token in tokens if token.count("/") == 2})

    async def one(kind: str, actor_id: str) -> ActorEntry:
        try:
            stats = await bus.ask(keys.stats(kind, actor_id), Ack(), expected=ActorStats, timeout_s=timeout_s)
        except BusError as exc:
            return ActorEntry(kind, actor_id, None, problem=f"no stats: {exc}")
        return ActorEntry(kind, actor_id, stats)

    return list(await asyncio.gather(*(one(kind, actor_id) for kind, actor_id in named)))


def as_json(entries: list[ActorEntry]) -> str:
    out: list[dict[str, Any]] = []
    for e in entries:
        item: dict[str, Any] = {"kind": e.kind, "id": e.id,
                                "stats": dataclasses.asdict(e.stats) if e.stats else None}
        if e.problem:
            item["problem"] = e.problem
        out.append(item)
    return json.dumps(out, indent=2)


def _figure(value: float) -> str:
    return f"{value:.0f}" if float(value).is_integer() else f"{value:.2f}"


def table(entries: list[ActorEntry]) -> str:
    """A plain-text table: one actor a line."""
    head = f"{'KIND':<18} {'ID':<18} {'HOST':<14} {'PID':>7} {'UP s':>7} {'IN':>8} {'OUT':>8} {'QUEUE':>5} " \
           f"{'ERRORS':>6}  FIGURES"
    lines = [head]
    for e in entries:
        s = e.stats
        if s is None:
            lines.append(f"{e.kind:<18} {e.id:<18} {e.problem}")
            continue
        shown = [f"{name}={_figure(s.figures[name])}" for name in KEY_FIGURES.get(e.kind, ()) if name in s.figures]
        shown += [f"{name}={value}" for name, value in sorted(s.labels.items()) if value and name != "map_sha256"]
        if "map_sha256" in s.labels:
            shown.append(f"map={s.labels['map_sha256'][:12]}")
        lines.append(f"{s.kind:<18} {s.id:<18} {s.host[:14]:<14} {s.pid:>7} {s.uptime_s:>7.0f} {s.messages_in:>8} "
                     f"{s.messages_out:>8} {s.queue_depth:>5} {sum(s.errors.values()) + s.dropped:>6}  "
                     + " ".join(shown))
    if not entries:
        lines.append("(no live actors on this mission)")
    return "\n".join(lines)


def heartbeat_line(s: ActorStats) -> str:
    """What a daemon prints every so often instead of a line per event."""
    shown = " ".join(f"{name} {_figure(s.figures[name])}" for name in KEY_FIGURES.get(s.kind, ())
                     if name in s.figures)
    errors = ", ".join(f"{kind} {n}" for kind, n in sorted(s.errors.items())) or "none"
    return (f"agora agent {s.kind} {s.id}: up {s.uptime_s:.0f} s, in {s.messages_in}, out {s.messages_out}, "
            f"queue {s.queue_depth}, dropped {s.dropped}, errors {errors}" + (f"; {shown}" if shown else ""))


def open_mesh(args: argparse.Namespace, command: str) -> Bus | None:
    """A client session to the mesh (the local router by default); None, with one line said, if none answers."""
    if not args.connect and not args.config:
        args.connect = [DEFAULT_ROUTER]
    if not args.mode:
        args.mode = "client"
    try:
        return Bus.open(config_from_args(args), mission=args.mission, name=f"agora/{command}")
    except zenoh.ZError as exc:
        print(f"agora {command}: cannot reach the mesh: {zenoh_reason(exc)}", file=sys.stderr)
        return None


async def status(args: argparse.Namespace) -> int:
    bus = open_mesh(args, "status")
    if bus is None:
        return 1
    try:
        entries = await survey(bus, timeout_s=args.timeout)
    finally:
        bus.close()
    print(as_json(entries) if args.json else table(entries))
    return 0


async def top(args: argparse.Namespace) -> int:
    """The status table, refreshed until Ctrl-C or SIGTERM."""
    stop = asyncio.Event()
    on_stop_signal(stop.set)
    bus = open_mesh(args, "top")
    if bus is None:
        return 1
    try:
        while not stop.is_set():
            entries = await survey(bus, timeout_s=args.timeout)
            sys.stdout.write("\x1b[H\x1b[2J" if sys.stdout.isatty() else "\n")
            print(f"agora top: mission {args.mission}, {len(entries)} actors (Ctrl-C ends)")
            print(table(entries), flush=True)
            try:
                await asyncio.wait_for(stop.wait(), args.period)
            except TimeoutError:
                pass
    finally:
        bus.close()
    return 0
