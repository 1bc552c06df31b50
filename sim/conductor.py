"""The conductor (sim only): the lockstep clock (docs/architecture.md).

For each tick k it publishes ``clock/tick`` k, waits until every robot has
published ``clock/done/{rid}`` for k, then asks each committer (world,
aggregator) to commit what was staged during k, in canonical order.

A live robot is never dropped: a robot whose liveliness token is present is
waited for however late it is (the tick is re-published in case it missed it,
and a warning says who is late, at most every few seconds); a robot is dropped
the moment its token goes (a killed process at once, a frozen one after the
Zenoh lease), and taken back if it comes back. The committers' and the reads'
asks are retried with growing deadlines while their owner is alive; a mission
that cannot go on (a committer gone, or silent past ``patience_s``) ends with
:class:`MissionStalled`, whose message is one line saying why. So reads during tick k
see the state of the end of tick k−1, and the same seed and configuration give the same map however messages
interleave. After the last tick it sends a final tick on which robots hand in
their unsold local maps, commits once more and gathers the metrics.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, TypeVar

from agora.agents.runtime import keys
from agora.agents.runtime.actor import Actor
from agora.agents.runtime.transport import Bus, BusError, NoResponder, RemoteError
from agora.schemas.common import Ack, ClockDone, ClockTick, CommitRequest, Metrics
from agora.schemas.mapping import MapAreaRequest, MapPatch, MapSummary, TeamState
from agora.schemas.robot import RobotState
from agora.schemas.sim import WorldTruth
from agora.sim.metrics import loop_closing_metrics, map_metrics, position_error_cells

log = logging.getLogger(__name__)
Progress = Callable[[int, dict[str, float]], None]
T = TypeVar("T")

REPUBLISH_S = 0.5
"""While robots are late, the tick is published again after this long (one may have missed it) ..."""
REPUBLISH_MAX_S = 8.0
"""... then after twice as long each time, up to this: every robot answers a repeated tick with
its done again, and on a busy machine a fixed short period would flood the conductor with them."""
WARN_EVERY_S = 5.0
"""At most one warning line per this many seconds about the same wait."""


class MissionStalled(RuntimeError):
    """The mission cannot go on; the message says why in one line."""


@dataclass
class MissionOutcome:
    ticks: int
    metrics: dict[str, float]
    summary: MapSummary
    truth: WorldTruth
    team: list[RobotState]
    global_map: object
    wall_s: float
    stop_reason: str
    tick_seconds: list[float] = field(default_factory=list)
    history: list[dict[str, float]] = field(default_factory=list)
    """The metrics every ``metrics_every`` ticks and at the end (each with its ``tick``): the mission's curves."""


class Conductor(Actor):
    kind = "conductor"

    def __init__(self, bus: Bus, *, robots: list[str], steps: int, committers: list[str], error_scale: float,
                 env_cells: int, metrics_every: int = 25, progress: Progress | None = None,
                 ask_timeout_s: float = 10.0, patience_s: float = 600.0,
                 stop_when_exhausted: bool = True) -> None:
        super().__init__(bus, "conductor")
        self.robots = sorted(robots)
        self.steps = steps
        self.committers = committers
        self.error_scale = error_scale
        self.env_cells = env_cells
        self.metrics_every = metrics_every
        self.progress = progress
        self.ask_timeout_s = ask_timeout_s
        """The first deadline of a commit or read; it doubles on every retry."""
        self.patience_s = patience_s
        """How long a service that is alive but silent is waited for before the mission stops."""
        self.waited_s: dict[str, float] = {}
        """Per robot, the longest it was waited for (seconds past the others)."""
        self.stop_when_exhausted = stop_when_exhausted
        self.readers = ("map-aggregator", "world")
        """The actor ids owning the keys the metrics are read from (aggregator, world)."""
        self.done: dict[int, set[str]] = {}
        """Robots done with each tick waited for (only the current one is ever kept)."""
        self.tick = 0
        """The latest tick published."""
        self.last_done: dict[str, int] = {}
        """The latest tick each robot said it was done with in its current run (the life of its
        liveliness token): a run's ticks never go backwards."""
        self.refusals: Counter[str] = Counter()
        """``done`` samples dropped as impossible, by reason ('backwards', 'ahead')."""
        self._done_event = asyncio.Event()
        self.gone: set[str] = set()
        self.outcome: asyncio.Future[MissionOutcome] = asyncio.get_running_loop().create_future()
        self._task: asyncio.Task[None] | None = None

    async def on_start(self) -> None:
        self.bus.subscribe(keys.CLOCK_DONE_ALL, self._on_done, expected=ClockDone, sender="actor")
        self.bus.watch_liveliness(keys.alive_all("robot"), self._robot_liveliness)
        self._task = asyncio.get_running_loop().create_task(self._conduct())
        self._task.add_done_callback(self._conduct_finished)

    def _conduct_finished(self, task: asyncio.Task[None]) -> None:
        if not self.outcome.done():
            if task.cancelled() or self.stopping:  # stopped from outside: no outcome, no error
                self.outcome.cancel()
            elif task.exception() is not None:
                self.outcome.set_exception(task.exception())

    async def on_stop(self) -> None:
        if self._task is not None and not self._task.done():
            self._task.cancel()
            await asyncio.gather(self._task, return_exceptions=True)  # before the bus closes under it

    async def _on_done(self, _key: str, msg: ClockDone) -> None:
        if (problem := self._done_problem(msg)) is not None:
            code, message = problem
            self.refusals[code] += 1
            log.warning("dropped clock/done/%s: %s (field tick)", msg.actor, message)
            return
        self.last_done[msg.actor] = msg.tick
        if msg.tick == self.tick:  # a late done of an earlier tick (a repeat) changes nothing
            self.done.setdefault(msg.tick, set()).add(msg.actor)
            self._done_event.set()

    def _done_problem(self, msg: ClockDone) -> tuple[str, str] | None:
        """Why no robot could have sent ``msg`` (docs/architecture.md, values are physical), or None."""
        if msg.tick > self.tick:
            return "ahead", f"done with tick {msg.tick}, but the latest tick published is {self.tick}"
        last = self.last_done.get(msg.actor, -1)
        if msg.tick < last:
            return "backwards", f"done with tick {msg.tick} after tick {last} in the same run"
        return None

    async def _robot_liveliness(self, key: str, alive: bool) -> None:
        rid = keys.last_chunk(key)
        (self.gone.discard if alive else self.gone.add)(rid)
        if not alive:
            self.last_done.pop(rid, None)  # its run ended: a restarted robot counts afresh
        self._done_event.set()

    async def wait_for_robots(self, *, timeout_s: float = 30.0) -> None:
        """Until every robot holds its liveliness token (it is subscribed by then)."""
        deadline = time.monotonic() + timeout_s
        while True:
            alive = {keys.last_chunk(k) for k in await self.bus.alive(keys.alive_all("robot"))}
            if set(self.robots) <= alive:
                return
            if time.monotonic() > deadline:
                raise MissionStalled(f"robots not alive after {timeout_s:g} s: "
                                     f"{', '.join(sorted(set(self.robots) - alive))}")
            if not await self.sleep(0.02):
                raise asyncio.CancelledError

    async def _run_tick(self, tick: int, *, final: bool = False) -> None:
        message = ClockTick(tick=tick, final=final)
        self.tick = tick
        self.bus.publish(keys.CLOCK_TICK, message)
        started = time.monotonic()
        warned = started
        republished = started
        republish_s = REPUBLISH_S
        while True:
            waiting = set(self.robots) - self.done.get(tick, set()) - self.gone
            if not waiting:
                break
            self._done_event.clear()
            try:
                await asyncio.wait_for(self._done_event.wait(), REPUBLISH_S)
            except TimeoutError:
                pass
            now = time.monotonic()
            if now - republished >= republish_s:
                self.bus.publish(keys.CLOCK_TICK, message)
                republished = now
                republish_s = min(2 * republish_s, REPUBLISH_MAX_S)
            if now - warned >= WARN_EVERY_S:
                late = sorted(set(self.robots) - self.done.get(tick, set()) - self.gone)
                if late:
                    log.warning("tick %d: waiting %.0f s for %s (alive, no done yet)", tick, now - started,
                                ", ".join(late))
                warned = now
        late_s = time.monotonic() - started
        for rid in set(self.robots) - self.gone:
            self.waited_s[rid] = max(self.waited_s.get(rid, 0.0), late_s)
        self.done.pop(tick, None)
        for committer in self.committers:
            await self._ask_service(keys.clock_commit(committer), CommitRequest(tick=tick), expected=Ack,
                                    owner=committer)

    async def _ask_service(self, suffix: str, msg: Any, *, expected: type[T], owner: str) -> T:
        """Ask a service, retrying with a doubling deadline while ``owner`` (an actor id) is alive;
        raise :class:`MissionStalled` once it is gone or silent for longer than ``patience_s``."""
        started = time.monotonic()
        timeout_s = self.ask_timeout_s
        while True:
            try:
                return await self.bus.ask(suffix, msg, expected=expected, timeout_s=timeout_s)
            except RemoteError as exc:
                if exc.error.code != "busy":
                    raise MissionStalled(f"{owner} refused {suffix}: {exc}") from exc
                problem: BusError = exc
            except BusError as exc:
                problem = exc
            waited_s = time.monotonic() - started
            if not await self._owner_alive(owner):
                raise MissionStalled(f"{owner} is gone (no liveliness token) while asked for {suffix} "
                                     f"after {waited_s:.0f} s: {problem}") from problem
            if waited_s >= self.patience_s:
                raise MissionStalled(f"{owner} is alive but gave no answer to {suffix} for {waited_s:.0f} s "
                                     f"(patience {self.patience_s:g} s): {problem}") from problem
            log.warning("%s: %s; %s is alive, asking again (deadline %.0f s)", suffix, problem, owner,
                        min(2 * timeout_s, self.patience_s))
            timeout_s = min(2 * timeout_s, self.patience_s)
            if isinstance(problem, (NoResponder, RemoteError)) and not await self.sleep(min(1.0, timeout_s)):
                raise asyncio.CancelledError

    async def _owner_alive(self, owner: str) -> bool:
        try:
            return bool(await self.bus.alive(f"alive/*/{owner}", timeout_s=self.ask_timeout_s))
        except BusError:
            return True  # no answer about it is not news of its end

    async def gather(self, tick: int) -> tuple[dict[str, float], MapSummary, WorldTruth, list[RobotState], object]:
        side = self.env_cells
        aggregator, world = self.readers
        patch = await self._ask_service(keys.MAP_AREA, MapAreaRequest(ix0=0, iy0=0, ix1=side, iy1=side),
                                        expected=MapPatch, owner=aggregator)
        summary = await self._ask_service(keys.MAP_SUMMARY, Ack(), expected=MapSummary, owner=aggregator)
        truth = await self._ask_service(keys.WORLD_TRUTH, Ack(), expected=WorldTruth, owner=world)
        team = await self._ask_service(keys.TEAM, Ack(), expected=TeamState, owner=aggregator)
        metrics = map_metrics(patch.cells, truth.occupied, error_scale=self.error_scale)
        metrics["avg_position_error_cells"] = position_error_cells(summary.scans, truth.scan_poses,
                                                                   cell_m=truth.cell_m)
        metrics.update(loop_closing_metrics(summary, truth))
        metrics["tick"] = float(tick)
        return metrics, summary, truth, list(team.robots), patch.cells

    async def _conduct(self) -> None:
        started = time.perf_counter()
        await self.wait_for_robots()
        tick_seconds: list[float] = []
        history: list[dict[str, float]] = []
        stop_reason = f"{self.steps} steps"
        tick = 0
        for tick in range(1, self.steps + 1):
            t0 = time.perf_counter()
            await self._run_tick(tick)
            tick_seconds.append(time.perf_counter() - t0)
            if self.metrics_every and tick % self.metrics_every == 0:
                metrics, _, _, team, _ = await self.gather(tick)
                history.append(metrics)
                self.bus.publish(keys.METRICS, _metrics_message(metrics))
                if self.progress and tick < self.steps:
                    self.progress(tick, metrics)
                if self.stop_when_exhausted and team and all(s.stopped for s in team):
                    stop_reason = "every robot stopped"
                    break
            if set(self.robots) <= self.gone:
                stop_reason = "every robot is gone"
                break
        await self._run_tick(tick + 1, final=True)
        metrics, summary, truth, team, grid = await self.gather(tick + 1)
        self.bus.publish(keys.METRICS, _metrics_message(metrics))
        if self.progress:  # the final figures, with the handed-in maps
            self.progress(tick, metrics)
        outcome = MissionOutcome(ticks=tick, metrics=metrics, summary=summary, truth=truth, team=team,
                                 global_map=grid, wall_s=time.perf_counter() - started, stop_reason=stop_reason,
                                 tick_seconds=tick_seconds, history=[*history, metrics])
        if not self.outcome.done():
            self.outcome.set_result(outcome)


def _metrics_message(metrics: dict[str, float]) -> Metrics:
    return Metrics(values=dict(metrics))
