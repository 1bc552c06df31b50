"""The robot actor: the sense → model → plan → act loop of fig. 2.3 over a driver, built from parts.

One iteration, each step a method of its own:

1. sense through the driver (footprint scan, compass, odometry of the last move);
2. model: dead reckoning; when the robot has moved into another local map it
   submits the one it leaves and fetches the new one; it asks the aggregator
   whether its local map is stale (``map/sync``) and re-fetches only then;
   it draws the scan into its local map (with a camera, the obstacle classifier
   turns the frame into that scan, 4.2.3), reads the team state and, in
   COLLABORATION mode, the coalitions;
3. plan: the behaviour control (fig. 2.2) checks the current behaviour and,
   when AVAILABLE, evaluates the profit-centric behaviours, on a live worker
   when there is one (4.2.2) and locally when none answers in time;
4. act through the driver, then report its state;
5. check stop: battery empty, error above emax, nothing profitable (``stopping``).

In lockstep an iteration runs on each ``clock/tick`` and ends with
``clock/done/{rid}``; running free it repeats every ``period_s`` until the robot
stops. A robot that cannot reach the aggregator keeps exploring alone.

The actor holds its parts, each with its own state and tests: the service client
(``services``), map trading (``map_trading``) and reading (``map_reading``), the
team (``team``), coalition membership (``collaboration``), the compute workers
(``worker_pool``) and the camera (``perception``).
"""

from __future__ import annotations

import asyncio
import logging
import secrets
import time
from collections import Counter, deque
from typing import Any

import numpy as np

from agora.agents.robot.coalition_member import CoalitionMember
from agora.agents.robot.collaboration import Collaboration, independent_requests
from agora.agents.robot.config import RobotConfig
from agora.agents.robot.map_reading import BUMP_RADIUS_M, MapReader
from agora.agents.robot.estimate import Estimate
from agora.agents.robot.map_trading import MapTrader
from agora.agents.robot.outbox import send_outbox
from agora.agents.robot.perception import Perception
from agora.agents.robot.services import ServiceClient
from agora.agents.robot.stopping import StopCheck, stop_reason
from agora.agents.robot.team import Team
from agora.agents.robot.vision import RobotFinder
from agora.agents.robot.worker_pool import WorkerPool
from agora.agents.runtime import keys
from agora.agents.runtime.actor import Actor
from agora.agents.runtime.transport import Bus
from agora.drivers.base import Driver, DriverError, Readings
from agora.robot_core.behaviours import default_registry
from agora.robot_core.behaviours.base import BehaviourRegistry, Handlers, RobotContext
from agora.robot_core.behaviours.names import BehaviourName
from agora.robot_core.control import BehaviourControl
from agora.robot_core.geometry import Pose, error_magnitude_cells2
from agora.robot_core.local_map import LocalMap, MapGeometry, SensorReading
from agora.robot_core.map_keeping import mark_disc_free, overlay, with_bumps
from agora.robot_core.motion import Move, parse_robot_file
from agora.robot_core.wire import pose_data
from agora.schemas.common import Ack, ClockDone, ClockTick
from agora.schemas.robot import RobotState
from agora.schemas.vision import CellClasses

log = logging.getLogger(__name__)
MAX_DECISIONS_PER_ITERATION = 3
TRAVELLING = {BehaviourName.WIDE_AREA_EXPLORATION, BehaviourName.FOLLOW_PATH, BehaviourName.CLOSE_LOOP,
              BehaviourName.RECONNAISSANCE, BehaviourName.SUPERVISION}
"""Behaviours that plan paths beyond the local map: the robot fetches its navigation map for them."""
MAX_INCARNATION = 2**63 - 1
"""Incarnations are drawn from 1..this (they travel as int64)."""


class RobotActor(Actor):
    kind = "robot"

    def __init__(self, bus: Bus, driver: Driver, config: RobotConfig, *,
                 registry: BehaviourRegistry | None = None) -> None:
        super().__init__(bus, config.rid)
        self.config = config
        self.driver = driver
        self.motion = parse_robot_file(config.robot_toml)
        self.control = BehaviourControl(registry or default_registry(), list(config.behaviours))
        self.tick = 0
        self.moves = 0
        self.battery_j = self.motion.battery_capacity_j
        self.incarnation = config.incarnation or secrets.randbelow(MAX_INCARNATION) + 1
        self.step_failures: Counter[str] = Counter()
        """Iterations that failed with an exception (logged and skipped), by exception type."""
        self.stopped_reason = ""
        self.estimate = Estimate(self.motion)
        """Where the robot thinks it is (dead reckoning), and the bumps it felt."""
        self.geometry: MapGeometry | None = None
        self.local_map: LocalMap | None = None
        self.step_seconds: list[float] = []
        self.memory: dict[str, Any] = {}
        """The behaviours' notes that outlive a stack entry (``RobotContext.memory``)."""
        self.handlers = Handlers()
        self.idle_ticks = 0
        self._events_logged = 0
        self.at_destination = False
        # The parts.
        self.services = ServiceClient(bus, rid=self.id, timeout_s=config.ask_timeout_s)
        """How the robot asks the aggregator, the arbiter and the team service (one way, one log line)."""
        self.trader = MapTrader(self.services, rid=self.id, incarnation=self.incarnation,
                                emax=config.economy.emax, resend_after_ticks=config.resend_after_ticks,
                                handlers=self.handlers)
        self.maps = MapReader(self.services, rid=self.id, terrain_routes=config.routes == "terrain")
        self.team = Team(self.services, rid=self.id)
        self.pool = WorkerPool(bus, timeout_s=config.compute_timeout_s, local=self.control.evaluate_locally)
        """The compute workers this robot offloads calculate_profit to (4.2.2)."""
        self.perception = Perception(bus, rid=self.id)
        self.collaboration: Collaboration | None = None
        """This robot's part in COLLABORATION mode; None in INDEPENDENT mode."""

    # ------------------------------------------------------------ what others read of the robot

    @property
    def pose(self) -> Pose:
        return self.estimate.pose

    @property
    def cov(self) -> np.ndarray:
        return self.estimate.cov

    @property
    def member(self) -> CoalitionMember | None:
        return self.collaboration.member if self.collaboration is not None else None

    @property
    def revenue(self) -> float:
        return self.trader.revenue

    @property
    def revenue_by_behaviour(self) -> dict[str, float]:
        return self.trader.revenue_by_behaviour

    @property
    def sold_maps(self) -> list[tuple[tuple[int, int], float]]:
        return self.trader.sold_maps

    @property
    def classified(self) -> deque[CellClasses]:
        return self.perception.classified

    @property
    def finder(self) -> RobotFinder | None:
        return self.perception.finder

    @property
    def offloaded(self) -> int:
        return self.pool.offloaded

    @property
    def computed_locally(self) -> int:
        return self.pool.computed_locally

    # ------------------------------------------------------------ lifecycle

    async def on_start(self) -> None:
        collaborating = self.config.mode == "collaboration"
        self.perception.load(self.motion, obstacle_model=self.config.obstacle_model,
                             robot_model=self.config.robot_model if collaborating else "")
        pose, env_cells, cell_m = await self.driver.start()
        self.estimate.pose = pose
        self.geometry = MapGeometry(env_cells=env_cells, cell_m=cell_m)
        self.local_map = await self.maps.fetch(self.geometry, self.geometry.index_for(pose.x_m, pose.y_m))
        # The robot stands on its start position: that ground is known free.
        mark_disc_free(self.local_map, (pose.x_m, pose.y_m), radius_m=self.motion.body_radius_m + 2 * cell_m,
                       error_scale=self.config.economy.emax)
        if collaborating:
            member = CoalitionMember(rid=self.id, robot_toml=self.config.robot_toml, emax=self.config.economy.emax,
                                     cell_m=cell_m)
            member.start_trail(-1, pose, self.cov)
            self.collaboration = Collaboration(self.services, member, explorers=self.config.explorers,
                                               emax=self.config.economy.emax, lockstep=self.config.lockstep)
        if self.config.use_workers:
            self.pool.watch()
        if self.config.lockstep:
            self.bus.subscribe(keys.CLOCK_TICK, self._on_tick, expected=ClockTick)
        else:
            self.every(self.config.period_s, lambda: self.step(self.tick + 1), name="steps")

    async def _on_tick(self, _key: str, tick: ClockTick) -> None:
        if tick.tick == self.tick + 1:
            if tick.final:
                await self.hand_in(tick.tick)
            else:
                await self.step(tick.tick)
        if tick.tick <= self.tick:  # a repeated tick: the conductor missed our done
            self.bus.publish(keys.clock_done(self.id), ClockDone(actor=self.id, tick=self.tick))

    # ------------------------------------------------------------ the loop

    @property
    def error_cells2(self) -> float:
        assert self.geometry is not None
        return error_magnitude_cells2(self.cov, cell_m=self.geometry.cell_m)

    @property
    def battery(self) -> float:
        return max(self.battery_j, 0.0) / self.motion.battery_capacity_j

    async def step(self, tick: int) -> None:
        if self.stopped_reason and not self.config.lockstep:
            return  # running free, a stopped robot is done: no more iterations, reports or ticks
        started = time.perf_counter()
        self.tick = tick
        if not self.stopped_reason:
            try:
                await self._iterate(tick)
            except DriverError as exc:
                if not self.stopping:  # while the mission shuts down, the world going first is expected
                    log.warning("%s: %s", self.id, exc)
            except Exception as exc:  # noqa: BLE001 - one bad iteration never stops the robot
                self.step_failures[type(exc).__name__] += 1
                log.error("%s tick %d: the iteration failed; going on", self.id, tick, exc_info=exc)
            await self._check_stop(tick)
        await self._report()
        self.step_seconds.append(time.perf_counter() - started)
        if self.config.lockstep:
            self.bus.publish(keys.clock_done(self.id), ClockDone(actor=self.id, tick=tick))

    async def _iterate(self, tick: int) -> None:
        readings = await self.driver.sense(tick)
        ctx = await self._model(tick, readings)
        move = await self._plan(ctx)
        await self._act(ctx, move)

    # ------------------------------------------------------------ model

    async def _model(self, tick: int, readings: Readings) -> RobotContext:
        """What the robot knows this iteration, as the behaviours' context."""
        assert self.geometry is not None and self.local_map is not None
        self.estimate.update(readings, others=self.team.others(), cell_m=self.geometry.cell_m)
        await self._follow_local_map()
        await self._sync()
        await self.trader.resend(self.tick)
        self._integrate(readings)
        others = await self.team.refresh(env_m=self.geometry.env_m)
        looking_for = self._looking_for()
        readings = self.perception.robots_in_view(readings, looking_for=looking_for, pose=self.pose,
                                                  cov_xy_m2=self.cov)
        coalition_fields: dict[str, Any] = {}
        if self.collaboration is not None:
            # A robot about to evaluate its behaviours considers the open proposals (fig. 5.5); so does a
            # free robot busy with one, which may bid while it goes on (``bid_while_busy``).
            considering = self.control.needs_evaluation() or self.collaboration.member.coalition is None
            coalition_fields = await self.collaboration.context(tick, sightings=list(readings.sightings),
                                                                team=self.team.states, considering=considering)
        nav_map = await self._navigation_map()
        bumps = self.estimate.bumps
        decide_on = with_bumps(self.local_map, list(bumps), radius_m=BUMP_RADIUS_M) if bumps else self.local_map
        return RobotContext(rid=self.id, tick=tick, pose=self.pose, cov_xy_m2=self.cov,
                            error_cells2=self.error_cells2, battery=self.battery, local_map=decide_on,
                            motion=self.motion, robot_toml=self.config.robot_toml, economy=self.config.economy,
                            others_m=others, standing=self.team.standing(), contact=readings.odometry.contact,
                            explored_threshold=self.config.explored_threshold, memory=self.memory,
                            planner=self.config.planner, estimate_planner=self.config.estimate_planner,
                            view_leeway_m=self.config.view_leeway_m, moves=self.moves,
                            wide_area=self.maps.wide_area, handlers=self.handlers, nav_map=nav_map,
                            **coalition_fields)

    async def _follow_local_map(self) -> None:
        """Moved into another local map: sell the one left, fetch the new one, keep what is known of the overlap."""
        assert self.geometry is not None and self.local_map is not None
        index = self.geometry.index_for(self.pose.x_m, self.pose.y_m)
        if tuple(index) == tuple(self.local_map.index):
            return
        old = tuple(self.local_map.index)
        previous = self.local_map
        self.trader.submit(previous)
        if self.member is not None:
            self.member.handed_in(previous)
        self.local_map = await self.maps.fetch(self.geometry, index)
        self._carry_over(previous)
        self.handlers.emit("local_map_changed", old, tuple(index))

    def _carry_over(self, previous: LocalMap) -> None:
        """Keep what the robot knows of the overlap with the local map it left.

        The aggregator may not have committed that map yet (lockstep commits at the
        barrier), so the fetched base can lack the robot's own latest data.
        """
        assert self.local_map is not None
        g = self.local_map.geometry
        base = self.local_map.base.copy()
        overlay(base, g.origin_cells(self.local_map.index), previous.grid, g.origin_cells(previous.index))
        self.local_map.rebase(base, error_scale=self.config.economy.emax)

    async def _sync(self) -> None:
        assert self.local_map is not None and self.geometry is not None
        status = await self.maps.sync(self.local_map)
        if status is None:
            return
        for receipt in status.receipts:
            self.trader.take_receipt(receipt)
        if status.stale:
            fresh = await self.maps.fetch(self.geometry, (self.local_map.index[0], self.local_map.index[1]))
            self.local_map.rebase(fresh.base, error_scale=self.config.economy.emax)

    def _integrate(self, readings: Readings) -> None:
        assert self.local_map is not None
        scan = self.perception.scan(readings)
        if scan is None:
            return
        reading = SensorReading(scan_id=scan.scan_id, pose=self.pose, error_cells2=self.error_cells2,
                                points_robot_m=scan.points_robot_m, occupied=scan.occupied)
        cells = self.local_map.integrate(reading, error_scale=self.config.economy.emax)
        if self.member is not None:
            self.member.add_scan(scan.scan_id, self.pose, self.cov, cells)

    def _looking_for(self) -> list[RobotState]:
        """The robots the vision detector looks for: an explorer's supervisor (5.2.1)."""
        if self.member is None:
            return []
        supervisor = self.member.supervisor_state(self.team.states)
        return [supervisor] if supervisor is not None else []

    async def _navigation_map(self) -> LocalMap | None:
        """For behaviours that travel beyond the local map: the wider map they plan over (FOLLOW_PATH)."""
        assert self.local_map is not None
        if BehaviourName.WIDE_AREA_EXPLORATION not in self.config.behaviours:
            return None
        await self.maps.refresh_wide_area()
        if not ({e.name for e in self.control.stack} & TRAVELLING or self.control.needs_evaluation()):
            return None
        trail = [(p.pose.x_m, p.pose.y_m) for p in self.member.trail] if self.member is not None else []
        return await self.maps.navigation_map(self.local_map, trail_m=trail, bumps_m=self.estimate.bumps,
                                              others_m=[(s.pose.x_m, s.pose.y_m) for s in self.team.others()],
                                              body_radius_m=self.motion.body_radius_m)

    # ------------------------------------------------------------ plan

    async def _plan(self, ctx: RobotContext) -> Move | None:
        """The behaviour control's move for this iteration (fig. 2.2), after evaluating if AVAILABLE."""
        collaboration = self.collaboration
        if collaboration is not None and collaboration.follow(ctx, self.control, cov=self.cov,
                                                              robot_toml=self.config.robot_toml):
            # Iterations idle before the change do not count against the new coalition: an explorer that
            # joined while idle otherwise left again on the next iteration.
            self.idle_ticks = 0
        move = None
        evaluated = False
        for _ in range(MAX_DECISIONS_PER_ITERATION):
            self.control.process(ctx)
            if self.control.needs_evaluation():
                evaluated = True
                await self._evaluate(ctx)
            move = self.control.act(ctx)
            # A behaviour that has nothing to do this iteration may have finished: look again
            # rather than waste the iteration standing still.
            if move is not None or self.control.needs_evaluation():
                break
        if collaboration is not None and not evaluated:
            collaboration.bid_while_busy(ctx, self.control)
        self.idle_ticks = self.idle_ticks + 1 if self.control.needs_evaluation() else 0
        return move

    async def _evaluate(self, ctx: RobotContext) -> None:
        """evaluateBehaviours (fig. 2.2): every profit-centric behaviour's profit, on the workers, then choose."""
        requests = self.control.profit_requests(ctx)
        if self.collaboration is None:
            requests = independent_requests(requests)
            self.control.choose(ctx, await self.pool.evaluate_all(requests))
            return
        requests = self.collaboration.requests(ctx, requests)
        replies = await self.pool.evaluate_all(requests)
        self.collaboration.choose(ctx, self.control, requests, replies, idle_ticks=self.idle_ticks)

    # ------------------------------------------------------------ act

    async def _act(self, ctx: RobotContext, move: Move | None) -> None:
        """Carry out what was decided: sell, close the loop, tell others, move."""
        if ctx.at_destination and not self.at_destination and self.collaboration is not None:
            # A supervisor at its post sells what it saw on the way, so that partners can plan to it.
            assert self.local_map is not None
            self.trader.submit(self.local_map)
        self.at_destination = ctx.at_destination
        if ctx.loop_closes:
            self._close_loop(ctx, *ctx.loop_closes[-1])
        if self.collaboration is not None:
            self.collaboration.leave_if_asked(ctx)
        self._log_decisions(ctx.tick, move)
        await send_outbox(self.services, ctx.outbox, rid=self.id)
        self.battery_j -= self.motion.battery_idle_j
        if move is not None:
            await self.driver.act(ctx.tick, move)
            self.moves += 1
            self.battery_j -= (self.motion.battery_rotation_j if move.kind == "rotate"
                               else self.motion.battery_forward_j)

    def _close_loop(self, ctx: RobotContext, supervisor: str, views: list[Any]) -> None:
        """CLOSE_LOOP saw the supervisor: take the corrected pose and map, resubmit the redrawn maps (5.2.3)."""
        if self.collaboration is None or self.local_map is None:
            return
        closed = self.collaboration.close_loop(ctx, supervisor, views, team=self.team.states, pose=self.pose,
                                               cov=self.cov, current=self.local_map, seq=self.trader.seq)
        if closed is None:
            return
        self.trader.queue_updates(closed.updates)
        self.estimate.correct(closed.pose, closed.cov)
        self.local_map = closed.local_map
        self.bus.publish(keys.robot_loop_close(self.id), self.collaboration.member.loops[-1])

    def _log_decisions(self, tick: int, move: Move | None) -> None:
        for event in self.control.events[self._events_logged:]:
            log.debug("%s tick %d: %s %s %s", self.id, event.tick, event.kind, event.behaviour, event.message)
        self._events_logged = len(self.control.events)
        log.debug("%s tick %d: %s pose (%.3f, %.3f, %.2f) move %s", self.id, tick, self.control.top.name,
                  self.pose.x_m, self.pose.y_m, self.pose.theta_rad, move)

    # ------------------------------------------------------------ check stop

    async def _check_stop(self, tick: int) -> None:
        """The end of every iteration, in lockstep and running free, failed part-way or not (``stopping``)."""
        if self.geometry is None:
            return
        error = self.error_cells2
        collaboration = self.collaboration
        reason = stop_reason(StopCheck(
            battery_j=self.battery_j, error_cells2=error, emax=self.config.economy.emax,
            idle_ticks=self.idle_ticks, idle_limit=self.config.idle_limit,
            may_go_on_above_emax=collaboration is not None and collaboration.may_go_on_above_emax(error),
            waiting_as_landmark=collaboration is not None and collaboration.waiting_as_landmark(error,
                                                                                                  self.team.states)))
        if not reason:
            return
        self.stopped_reason = reason
        log.info("%s tick %d: stopped: %s", self.id, tick, reason)
        if collaboration is not None:
            await collaboration.leave_when_stopping(tick, reason)
        if not self.config.lockstep:
            # No final tick will come: hand in what is unsold now, as a lockstep robot does at the end.
            await self._hand_in_unsold()

    # ------------------------------------------------------------ figures and state

    def figures(self) -> dict[str, float]:
        figures = {"tick": float(self.tick), "error_cells2": self.error_cells2 if self.geometry else 0.0,
                   "revenue": self.revenue, "battery": self.battery, "moves": float(self.moves),
                   "unacked": float(len(self.trader.unacked))}
        return figures | self.pool.figures() | self.services.figures()

    def labels(self) -> dict[str, str]:
        return {"behaviour": self.control.top.name, "stop_reason": self.stopped_reason}

    def state(self) -> RobotState:
        top = self.control.top
        target = top.navigation.target_point if top.name != BehaviourName.AVAILABLE else None
        coalition = self.member.coalition if self.member is not None else None
        return RobotState(rid=self.id, tick=self.tick, pose=pose_data(self.pose),
                          cov_xy_m2=np.asarray(self.cov, dtype=np.float64), error_cells2=self.error_cells2,
                          behaviour=str(top.name), target=target, battery=self.battery, revenue=self.revenue,
                          moves=self.moves, plan_m=list(top.plan_m),
                          is_at_destination=self.at_destination,
                          coalition=coalition.coalition_id if coalition is not None else None,
                          stopped=bool(self.stopped_reason), stop_reason=self.stopped_reason,
                          incarnation=self.incarnation)

    async def _report(self) -> None:
        state = self.state()
        await self.services.ask("team_report", keys.team_report(self.id), state, expected=Ack)
        self.bus.publish(keys.robot_state(self.id), state)

    async def _hand_in_unsold(self) -> None:
        """Offer the current local map and everything unacknowledged."""
        if self.local_map is not None:
            self.trader.submit(self.local_map)
            self.local_map = LocalMap.from_base(self.local_map.geometry, self.local_map.index, self.local_map.grid)
        self.trader.send_all_now()
        await self.trader.resend(self.tick)

    async def hand_in(self, tick: int) -> None:
        """End of mission (the final tick): offer the current local map and everything unacknowledged."""
        self.tick = tick
        await self._hand_in_unsold()
        if self.config.lockstep:
            self.bus.publish(keys.clock_done(self.id), ClockDone(actor=self.id, tick=tick))

    async def on_stop(self) -> None:
        # Running free there is no final tick: hand in what is unsold, if the aggregator is there.
        if not self.config.lockstep and self.local_map is not None and not self.bus.closed:
            try:
                await asyncio.wait_for(self.hand_in(self.tick), timeout=self.config.ask_timeout_s * 2)
            except TimeoutError:
                log.warning("%s: final submissions timed out", self.id)
