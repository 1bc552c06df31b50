"""``agora up PLAN.toml [--host NAME]``: start the actors a launch plan places on this host.

A plan says which actor runs where, as a dataflow file would::

    [plan]
    mission = "sim"                       # the key prefix every actor uses, or a mission file:
    # mission = "../missions/default.toml"  # (relative to the plan) given to every actor as --mission
    connect = "tcp/127.0.0.1:7447"        # where the actors reach the mesh (a site router)
    restart = "on-failure"                # never | on-failure (per actor too)

    [[actors]]
    kind = "router"
    host = "site"
    listen = "tcp/0.0.0.0:7447"

    [[actors]]
    kind = "robot"
    ids = ["r1", "r2"]                    # one actor per id
    host = "robots"
    args = { period = 0.05 }              # flags of `agora agent robot`

Each actor runs as its own ``agora agent`` (or ``agora router``) process; its output
lines are prefixed with its name. The router comes first, robots last (they need
the services to spawn and sell). An actor that exits with an error is restarted
when its policy says so, after a backoff that doubles while it keeps failing.
Ctrl-C or SIGTERM stops them all: SIGINT to each, robots first and the router
last, then SIGKILL for any that has not exited within the grace period.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import signal
import socket
import sys
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from agora.agents.runtime.signals import on_stop_signal

KINDS = ("router", "world", "map-aggregator", "coalition-arbiter", "worker", "robot", "recorder")
START_ORDER = {"router": 0, "world": 1, "map-aggregator": 1, "coalition-arbiter": 1, "worker": 1, "recorder": 1,
               "robot": 2}
"""Who starts first: the router, then the services together, then the robots once the services serve;
stopping goes the other way round."""
POLICIES = ("never", "on-failure")
READY_LINE = ": running"
"""What every daemon prints once it serves (``agora router ...: running``, ``agora agent KIND ID: running``)."""


class PlanError(ValueError):
    """A plan that cannot be run; the message names the file and the entry."""


@dataclass(frozen=True)
class ActorPlan:
    kind: str
    actor_id: str
    host: str
    argv: list[str]
    restart: str

    @property
    def name(self) -> str:
        return self.kind if self.kind in ("router", "world", "map-aggregator", "coalition-arbiter") \
            else self.actor_id


@dataclass
class Plan:
    path: Path
    mission: str
    actors: list[ActorPlan] = field(default_factory=list)

    @property
    def hosts(self) -> list[str]:
        return sorted({a.host for a in self.actors})

    def on_host(self, host: str) -> list[ActorPlan]:
        return sorted((a for a in self.actors if a.host == host), key=lambda a: (START_ORDER[a.kind], a.actor_id))


def _flags(args: dict[str, Any], where: str) -> list[str]:
    out: list[str] = []
    for name, value in args.items():
        flag = "--" + name.replace("_", "-")
        if isinstance(value, bool):
            if value:
                out.append(flag)
        elif isinstance(value, (int, float, str)):
            out += [flag, str(value)]
        else:
            raise PlanError(f"{where}: args.{name} must be a number, a string or true/false, got {value!r}")
    return out


def _mission(plan: Path, value: Any) -> tuple[str, str]:
    """(the mission's name, what every actor is given as ``--mission``) for ``[plan] mission``.

    A value ending in ``.toml`` is a mission file, relative to the plan: every actor reads the same settings
    from it (``agora agent KIND --mission FILE``) and its ``mission`` key is the name."""
    if not isinstance(value, str) or not value:
        raise PlanError(f"{plan}: [plan] mission must be a mission name or a mission file, got {value!r}")
    if not value.endswith(".toml"):
        return value, value
    file = (Path(plan).parent / value).resolve()
    try:
        table = tomllib.loads(file.read_text(encoding="utf-8")).get("mission", {})
    except OSError as exc:
        raise PlanError(f"{plan}: [plan] mission: cannot read the mission file {file}: {exc.strerror}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise PlanError(f"{plan}: [plan] mission: {file} is not TOML: {exc}") from exc
    return str(table.get("mission", "sim")), str(file)


@dataclass(frozen=True)
class _AgentArgs:
    """What every ``agora agent`` of a plan is given: its mission and where the mesh is."""

    plan: Path
    mission: str
    connect: str | None

    def argv(self, kind: str, actor_id: str) -> list[str]:
        if not self.connect:
            raise PlanError(f"{self.plan}: [plan] connect = ENDPOINT is needed for the actors to reach the mesh")
        return ["agent", kind, "--id", actor_id, "--mission", self.mission, "--mode", "client",
                "--connect", str(self.connect)]


def _entry_actors(entry: dict[str, Any], *, where: str, default_policy: str, agent: _AgentArgs) -> list[ActorPlan]:
    """The actors one ``[[actors]]`` entry places (one per id)."""
    kind = entry.get("kind")
    if kind not in KINDS:
        raise PlanError(f"{where}: kind must be one of {list(KINDS)}, got {kind!r}")
    unknown = set(entry) - {"kind", "id", "ids", "host", "args", "restart", "listen"}
    if unknown:
        raise PlanError(f"{where}: unknown keys {sorted(unknown)}")
    host = entry.get("host")
    if not isinstance(host, str) or not host:
        raise PlanError(f"{where}: host must name the host this actor runs on")
    policy = entry.get("restart", default_policy)
    if policy not in POLICIES:
        raise PlanError(f"{where}: restart must be one of {list(POLICIES)}, got {policy!r}")
    flags = _flags(entry.get("args", {}), where)
    if kind == "router" and not entry.get("listen"):
        raise PlanError(f"{where}: a router needs listen = ENDPOINT")
    actors = []
    for actor_id in entry.get("ids", [entry["id"]] if "id" in entry else [kind]):
        argv = ["router", "--listen", str(entry["listen"])] if kind == "router" \
            else agent.argv(kind, str(actor_id))
        actors.append(ActorPlan(kind=kind, actor_id=str(actor_id), host=host, argv=[*argv, *flags], restart=policy))
    return actors


def load_plan(path: Path) -> Plan:
    """Read and check a plan; every problem is a PlanError naming the entry."""
    try:
        data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as exc:
        raise PlanError(f"cannot read plan {path}: {exc.strerror}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise PlanError(f"plan {path} is not TOML: {exc}") from exc
    head = data.get("plan", {})
    unknown = set(head) - {"mission", "connect", "restart", "backoff_s"}
    if unknown:
        raise PlanError(f"{path}: [plan] has unknown keys {sorted(unknown)}")
    mission, mission_arg = _mission(path, head.get("mission", "sim"))
    connect = head.get("connect")
    default_policy = head.get("restart", "on-failure")
    plan = Plan(path=Path(path), mission=mission)
    for n, entry in enumerate(data.get("actors", []), start=1):
        plan.actors += _entry_actors(entry, where=f"{path}: actors entry {n}", default_policy=default_policy,
                                     agent=_AgentArgs(plan=Path(path), mission=mission_arg, connect=connect))
    names = [(a.host, a.name) for a in plan.actors]
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise PlanError(f"{path}: actors named twice on one host: {duplicates}")
    if not plan.actors:
        raise PlanError(f"{path}: the plan places no actors ([[actors]] entries)")
    return plan


def choose_host(plan: Plan, host: str | None) -> str:
    if host is not None:
        if host not in plan.hosts:
            raise PlanError(f"{plan.path}: no actors on host {host!r}; the plan's hosts are {plan.hosts}")
        return host
    if len(plan.hosts) == 1:
        return plan.hosts[0]
    here = socket.gethostname()
    if here in plan.hosts:
        return here
    raise PlanError(f"{plan.path} places actors on {plan.hosts}: say which this is with --host NAME")


class Supervised:
    """One actor's process, restarted according to its policy."""

    def __init__(self, actor: ActorPlan, *, backoff_s: float, out: Any) -> None:
        self.actor = actor
        self.backoff_s = backoff_s
        self.out = out
        self.proc: asyncio.subprocess.Process | None = None
        self.ready = asyncio.Event()
        self._stop = asyncio.Event()
        self.starts = 0

    @property
    def stopping(self) -> bool:
        return self._stop.is_set()

    def say(self, line: str) -> None:
        print(f"[{self.actor.name}] {line}", file=self.out, flush=True)

    async def _pump(self, stream: asyncio.StreamReader) -> None:
        while line := await stream.readline():
            text = line.decode(errors="replace").rstrip("\n")
            if READY_LINE in text:
                self.ready.set()
            self.say(text)

    async def run(self) -> None:
        wait_s = self.backoff_s
        while not self.stopping:
            self.starts += 1
            started = time.monotonic()
            self.proc = await asyncio.create_subprocess_exec(
                sys.executable, "-m", "agora.deploy.cli", *self.actor.argv, stdin=asyncio.subprocess.DEVNULL,
                stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.STDOUT,
                env=dict(os.environ, PYTHONUNBUFFERED="1"), start_new_session=True)
            assert self.proc.stdout is not None
            await self._pump(self.proc.stdout)
            code = await self.proc.wait()
            if self.stopping:
                return
            if code == 0 or self.actor.restart == "never":
                self.say(f"exited with code {code}; not restarted (restart = {self.actor.restart!r})")
                return
            if time.monotonic() - started > 60.0:
                wait_s = self.backoff_s  # it ran a good while: a fresh failure, not a crash loop
            self.say(f"exited with code {code}; restarting in {wait_s:g} s")
            try:
                await asyncio.wait_for(self._stop.wait(), wait_s)  # the backoff, cut short by a stop
            except TimeoutError:
                wait_s = min(wait_s * 2, 30.0)

    def interrupt(self) -> None:
        self._stop.set()
        if self.proc is not None and self.proc.returncode is None:
            self.proc.send_signal(signal.SIGINT)

    def kill(self) -> None:
        if self.proc is not None and self.proc.returncode is None:
            self.proc.kill()


async def up(plan: Plan, host: str, *, grace_s: float = 10.0, out: Any = sys.stdout) -> int:
    """Run this host's actors until a stop signal; 0 once all have stopped."""
    actors = plan.on_host(host)
    stop = asyncio.Event()
    remove = on_stop_signal(stop.set)
    supervised = [Supervised(a, backoff_s=1.0, out=out) for a in actors]
    tasks: list[asyncio.Task[None]] = []
    print(f"agora up: {len(actors)} actors of {plan.path.name} on host {host} (mission {plan.mission}); "
          f"Ctrl-C stops them", file=out, flush=True)
    try:
        for stage in sorted({START_ORDER[a.kind] for a in actors}):
            batch = [s for s in supervised if START_ORDER[s.actor.kind] == stage]
            tasks += [asyncio.get_running_loop().create_task(s.run()) for s in batch]
            # The next stage waits for this one to serve (or for the stop signal).
            if not await _first(asyncio.gather(*(s.ready.wait() for s in batch)), or_else=stop):
                break
        await stop.wait()
    finally:
        remove()
        print("agora up: stopping", file=out, flush=True)
        for s in reversed(supervised):
            s.interrupt()
        if tasks:
            _, pending = await asyncio.wait(tasks, timeout=grace_s)
            for s in supervised:
                s.kill()  # whatever did not stop within the grace period
            if pending:
                await asyncio.wait(pending, timeout=5.0)
    return 0


async def _first(work: Any, *, or_else: asyncio.Event) -> bool:
    """Await ``work`` unless ``or_else`` is set first; True if ``work`` finished."""
    task = asyncio.ensure_future(work)
    other = asyncio.ensure_future(or_else.wait())
    try:
        await asyncio.wait({task, other}, return_when=asyncio.FIRST_COMPLETED)
        return task.done() and not task.cancelled()
    finally:
        for pending in (task, other):
            pending.cancel()
        await asyncio.gather(task, other, return_exceptions=True)


def main(args: argparse.Namespace) -> int:
    try:
        plan = load_plan(args.plan)
        host = choose_host(plan, args.host)
    except PlanError as exc:
        print(f"agora up: {exc}", file=sys.stderr)
        return 2
    return asyncio.run(up(plan, host, grace_s=args.grace))


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("up", help="start the actors a launch plan places on this host")
    p.add_argument("plan", type=Path, help="a launch plan (deploy/plans/local.toml is one host)")
    p.add_argument("--host", help="which of the plan's hosts this is (default: the only one, or this host's name)")
    p.add_argument("--grace", type=float, default=10.0, metavar="S",
                   help="seconds the actors get to stop on SIGINT before they are killed")
