"""The robot actor: the sense → model → plan → act loop of fig. 2.3 over a driver.

One iteration:
1. sense through the driver (footprint scan, compass, odometry of the last move);
   with a camera, the obstacle classifier turns the frame into that scan (4.2.3)
   and the robot publishes the cell classes on ``robots/{rid}/sensors/cells``;
2. model: dead reckoning; when the robot has moved into another local map it
   submits the one it leaves and fetches the new one; it asks the aggregator
   whether its local map is stale (``map/sync``) and re-fetches only then;
   it draws the scan into its local map and reads the team state;
3. plan: the behaviour control (fig. 2.2) checks the current behaviour and,
   when AVAILABLE, evaluates the profit-centric behaviours, on a live worker
   when there is one (4.2.2) and locally when none answers in time;
4. act through the driver, then report its state.

In lockstep an iteration runs on each ``clock/tick`` and ends with
``clock/done/{rid}``; running free it repeats every ``period_s``. A robot that
cannot reach the aggregator keeps exploring alone: unacknowledged submissions
are kept and resent until a receipt comes back.

Map trading is in ``agents/robot_maps.py``, COLLABORATION mode (coalitions,
loop closes) in ``agents/robot_collaboration.py``: mixins of this actor.
"""

from __future__ import annotations

import asyncio
import dataclasses
import logging
import math
import secrets
import time
from collections import Counter, deque

from pathlib import Path

import numpy as np

from agora.agents.robot.coalition_member import CoalitionMember
from agora.agents.robot.collaboration import Collaborating
from agora.agents.robot.map_trading import BUMP_RADIUS_M, MapTrading
from agora.agents.runtime import keys
from agora.agents.runtime.actor import Actor
from agora.agents.runtime.bus import Bus, BusError
from agora.agents.robot.config import RobotConfig
from agora.agents.robot.worker_pool import WorkerPool
from agora.drivers.base import Driver, DriverError, Readings
from agora.robot_core.behaviours import default_registry
from agora.robot_core.behaviours.base import BehaviourRegistry, Handlers, RobotContext
from agora.robot_core.control import BehaviourControl
from agora.robot_core.estimation import dead_reckon
from agora.robot_core.geometry import Pose, error_magnitude_cells2
from agora.robot_core.local_map import LocalMap, MapGeometry, SensorReading
from agora.robot_core.map_keeping import mark_disc_free, overlay, with_bumps
from agora.robot_core.motion import Move, parse_robot_file
from agora.schemas.coalition import Bid, CoalitionReceipt, LeaveRequest, Proposal
from agora.schemas.common import Ack, ClockDone, ClockTick
from agora.schemas.compute import Economy
from agora.schemas.mapping import (
    BlockedReport,
    LocalMapSubmission,
    TeamRequest,
    TeamState,
    WideAreaGrid,
)
from agora.agents.robot.vision import RobotFinder
from agora.robot_core.vision import model_file, robot_model_file
from agora.robot_core.vision.robot_detection import RobotModels
from agora.robot_core.vision.camera import CameraModel
from agora.robot_core.vision.classifier import ObstacleModel
from agora.robot_core.vision.to_scan import FrameToScan
from agora.schemas.robot import CameraFrame, FootprintScan, RobotState
from agora.schemas.vision import CellClasses
from agora.robot_core.wire import pose_data

log = logging.getLogger(__name__)
MAX_DECISIONS_PER_ITERATION = 3
TRAVELLING = {"WIDE_AREA_EXPLORATION", "FOLLOW_PATH", "CLOSE_LOOP", "RECONNAISSANCE", "SUPERVISION"}
"""Behaviours that plan paths beyond the local map: the robot fetches its navigation map for them."""
CLASSIFIED_KEPT = 5000
"""Frames whose cell classes a robot keeps in memory (camera sensor only)."""
BUMPS_KEPT = 40
"""Places the bumper found an obstacle that a robot remembers for planning."""
ROBOT_BUMP_M = 0.3
"""A bump this near another robot's reported position was that robot."""
MAX_INCARNATION = 2**63 - 1
"""Incarnations are drawn from 1..this (they travel as int64)."""
TEAM_MARGIN_M = 0.5
"""A team entry this far off the floor (or not finite) is ignored: no robot stands there."""


def _read_file(path: str, what: str) -> bytes:
    """A model file's bytes, or a ModelFileError saying which file could not be read."""
    try:
        return Path(path).read_bytes()
    except OSError as exc:
        raise model_file.ModelFileError(f"cannot read {what} {path}: {exc.strerror}") from exc


def _read_model(path: str) -> ObstacleModel:
    return model_file.loads(_read_file(path, "obstacle model"), source=path)


def _read_robot_model(path: str) -> RobotModels:
    return robot_model_file.loads(_read_file(path, "robot model"), source=path)


class RobotActor(Collaborating, MapTrading, Actor):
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
        self.revenue = 0.0
        self.battery_j = self.motion.battery_capacity_j
        self.incarnation = config.incarnation or secrets.randbelow(MAX_INCARNATION) + 1
        self.seq = 0
        self.refused_submissions: Counter[str] = Counter()
        """Submissions the aggregator refused with a typed error (dropped, not resent), by code."""
        self.step_failures: Counter[str] = Counter()
        """Iterations that failed with an exception (logged and skipped), by exception type."""
        self.unacked: dict[int, tuple[int, LocalMapSubmission]] = {}
        self.pool = WorkerPool(bus, timeout_s=config.compute_timeout_s, local=self.control.evaluate_locally)
        """The compute workers this robot offloads calculate_profit to (4.2.2)."""
        self.stopped_reason = ""
        self.pose = Pose(0.0, 0.0, 0.0)
        self.cov = np.zeros((2, 2))
        self.geometry: MapGeometry | None = None
        self.local_map: LocalMap | None = None
        self.step_seconds: list[float] = []
        self.memory: dict[str, object] = {}
        self.handlers = Handlers()
        self.revenue_by_behaviour: dict[str, float] = {}
        self.idle_ticks = 0
        self.submitted_fraction: dict[int, float] = {}
        self.sold_maps: list[tuple[tuple[int, int], float]] = []
        """Every local-map submission that sold new data: its index and the fraction of it mapped when
        handed in (table 4.4, fig. 4.22 count local maps submitted to the aggregator)."""
        self._events_logged = 0
        self.wide_area: WideAreaGrid | None = None
        self.team_states: dict[str, RobotState] = {}
        self.member: CoalitionMember | None = None
        """This robot's part in COLLABORATION mode; None in INDEPENDENT mode."""
        self.at_destination = False
        self.bumps: deque[tuple[float, float]] = deque(maxlen=BUMPS_KEPT)
        """Where the bumper found an obstacle its camera had not seen (the navigation map marks them)."""
        self.proposal: tuple[str, int] | None = None
        """This robot's open proposal (id, expiry tick)."""
        self.propose_after = 0
        self.vision: FrameToScan | None = None
        self.classified: deque[CellClasses] = deque(maxlen=CLASSIFIED_KEPT)
        """The latest frames' cell classes, as published (for scoring outside the robot)."""
        self.finder: RobotFinder | None = None
        """The vision detector of other robots (camera frames, COLLABORATION mode, ``robot_model``)."""

    # ------------------------------------------------------------ lifecycle

    async def on_start(self) -> None:
        if self.config.obstacle_model:
            self.vision = FrameToScan.create(_read_model(self.config.obstacle_model),
                                             CameraModel.from_motion(self.motion))
        if self.config.robot_model and self.config.mode == "collaboration":
            self.finder = RobotFinder(_read_robot_model(self.config.robot_model), CameraModel.from_motion(self.motion),
                                      self.motion)
        pose, env_cells, cell_m = await self.driver.start()
        self.pose = pose
        self.geometry = MapGeometry(env_cells=env_cells, cell_m=cell_m)
        self.local_map = await self._fetch_local_map(self.geometry.index_for(pose.x_m, pose.y_m))
        # The robot stands on its start position: that ground is known free.
        mark_disc_free(self.local_map, (pose.x_m, pose.y_m), radius_m=self.motion.body_radius_m + 2 * cell_m,
                       error_scale=self.config.economy.emax)
        if self.config.mode == "collaboration":
            self.member = CoalitionMember(rid=self.id, robot_toml=self.config.robot_toml,
                                          emax=self.config.economy.emax, cell_m=cell_m)
            self.member.start_trail(-1, pose, self.cov)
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
        await self._report()
        self.step_seconds.append(time.perf_counter() - started)
        if self.config.lockstep:
            self.bus.publish(keys.clock_done(self.id), ClockDone(actor=self.id, tick=tick))

    async def _iterate(self, tick: int) -> None:
        assert self.geometry is not None and self.local_map is not None
        readings = await self.driver.sense(tick)
        self._update_estimate(readings)
        index = self.geometry.index_for(self.pose.x_m, self.pose.y_m)
        if tuple(index) != tuple(self.local_map.index):
            old = tuple(self.local_map.index)
            previous = self.local_map
            self._submit_local_map()
            if self.member is not None:
                self.member.handed_in(previous)
            self.local_map = await self._fetch_local_map(index)
            self._carry_over(previous)
            self.handlers.emit("local_map_changed", old, tuple(index))
        await self._sync()
        await self._resend_unacked()
        self._integrate(readings)
        others = await self._team()
        readings = self._robots_in_view(readings)
        coalition_fields = await self._coalition_context(tick, readings)
        nav_map = None
        if "WIDE_AREA_EXPLORATION" in self.config.behaviours:
            await self._refresh_wide_area()
            if {e.name for e in self.control.stack} & TRAVELLING \
                    or self.control.needs_evaluation():
                nav_map = await self._navigation_map()
        decide_on = with_bumps(self.local_map, list(self.bumps), radius_m=BUMP_RADIUS_M) if self.bumps \
            else self.local_map
        ctx = RobotContext(rid=self.id, tick=tick, pose=self.pose, cov_xy_m2=self.cov,
                           error_cells2=self.error_cells2, battery=self.battery, local_map=decide_on,
                           motion=self.motion, robot_toml=self.config.robot_toml, economy=self.config.economy,
                           others_m=others, standing=self._standing(), contact=readings.odometry.contact,
                           explored_threshold=self.config.explored_threshold, memory=self.memory,
                           planner=self.config.planner, estimate_planner=self.config.estimate_planner,
                           view_leeway_m=self.config.view_leeway_m,
                           moves=self.moves, wide_area=self.wide_area,
                           handlers=self.handlers, nav_map=nav_map, **coalition_fields)
        self._follow_coalition(ctx)
        move = None
        evaluated = False
        for _ in range(MAX_DECISIONS_PER_ITERATION):
            self.control.process(ctx)
            if self.control.needs_evaluation():
                evaluated = True
                requests = self._profit_requests(ctx)
                replies = await self.pool.evaluate_all(requests)
                if self.member is None:
                    self.control.choose(ctx, replies)
                else:
                    self._choose_collaborating(ctx, requests, replies)
            move = self.control.act(ctx)
            # A behaviour that has nothing to do this iteration may have finished: look again
            # rather than waste the iteration standing still.
            if move is not None or self.control.needs_evaluation():
                break
        if self.member is not None and not evaluated:
            self._bid_while_busy(ctx)
        self.idle_ticks = self.idle_ticks + 1 if self.control.needs_evaluation() else 0
        if ctx.at_destination and not self.at_destination and self.member is not None:
            # A supervisor at its post sells what it saw on the way, so that partners can plan to it.
            self._submit_local_map()
        self.at_destination = ctx.at_destination
        if ctx.loop_closes:
            self._close_loop(ctx, *ctx.loop_closes[-1])
        self._leave_if_asked(ctx)
        for event in self.control.events[self._events_logged:]:
            log.debug("%s tick %d: %s %s %s", self.id, event.tick, event.kind, event.behaviour, event.message)
        self._events_logged = len(self.control.events)
        log.debug("%s tick %d: %s pose (%.3f, %.3f, %.2f) move %s", self.id, tick, self.control.top.name,
                  self.pose.x_m, self.pose.y_m, self.pose.theta_rad, move)
        await self._send_outbox(ctx)
        self.battery_j -= self.motion.battery_idle_j
        if move is not None:
            await self.driver.act(tick, move)
            self.moves += 1
            self.battery_j -= (self.motion.battery_rotation_j if move.kind == "rotate"
                               else self.motion.battery_forward_j)
        if self.battery_j <= 0.0:
            self.stopped_reason = "battery empty"
        elif self.error_cells2 > self.config.economy.emax and not self._may_close_loop():
            self.stopped_reason = "localisation error above emax: its data would be refused"
        elif self.config.idle_limit and self.idle_ticks >= self.config.idle_limit and not self._waiting_as_landmark():
            self.stopped_reason = f"nothing profitable for {self.idle_ticks} iterations"
        if self.stopped_reason:
            log.info("%s tick %d: stopped: %s", self.id, tick, self.stopped_reason)
            await self._leave_when_stopping(tick)

    def _update_estimate(self, readings: Readings) -> None:
        odometry = readings.odometry
        move = None
        if odometry.kind == "rotate":
            move = Move.rotate(odometry.direction)
        elif odometry.kind == "forward":
            move = Move.forward(odometry.burst_us)
        self.pose, self.cov = dead_reckon(self.pose, self.cov, move, readings.compass.theta_rad, self.motion,
                                          contact=odometry.contact)
        if odometry.contact and odometry.kind == "forward" and self.geometry is not None:
            ahead = self.motion.body_radius_m + self.geometry.cell_m
            bump = (self.pose.x_m + ahead * math.cos(self.pose.theta_rad),
                    self.pose.y_m + ahead * math.sin(self.pose.theta_rad))
            # Another robot there moves on: only a bump where no robot stands is an obstacle.
            if all(math.hypot(s.pose.x_m - bump[0], s.pose.y_m - bump[1]) > ROBOT_BUMP_M
                   for rid, s in self.team_states.items() if rid != self.id):
                self.bumps.append(bump)

    def _scan_of_frame(self, frame: CameraFrame) -> FootprintScan:
        """Camera frame → the same footprint scan the ideal sensor gives, through the classifier (4.2.3)."""
        if self.vision is None:
            raise DriverError(f"{self.id}: the driver delivers camera frames but the robot has no obstacle model "
                              "(RobotConfig.obstacle_model)")
        classes, points, occupied = self.vision(frame.rgb)
        cells = CellClasses(rid=self.id, tick=frame.tick, scan_id=frame.scan_id, classes=classes)
        self.classified.append(cells)
        scan = FootprintScan(rid=self.id, tick=frame.tick, scan_id=frame.scan_id, points_robot_m=points,
                             occupied=occupied)
        self.bus.publish(keys.robot_sensor(self.id, "cells"), cells)
        self.bus.publish(keys.robot_sensor(self.id, "footprint"), scan)
        return scan

    def _robots_in_view(self, readings: Readings) -> Readings:
        """With the vision detector, the sightings are what it finds of the supervisor in the frame (5.2.1)."""
        if self.finder is None or readings.frame is None:
            return readings
        looking_for = []
        if self.member is not None:
            supervisor = self.member.supervisor_state(self.team_states)
            if supervisor is not None:
                looking_for.append(supervisor)
        frame = readings.frame
        seen = self.finder.sightings(frame.rgb, pose=self.pose, cov_xy_m2=self.cov, looking_for=looking_for,
                                     scan_id=frame.scan_id) if looking_for else []
        return dataclasses.replace(readings, sightings=seen)

    def _integrate(self, readings: Readings) -> None:
        assert self.local_map is not None
        scan = readings.scan
        if scan is None:
            if readings.frame is None:
                return
            scan = self._scan_of_frame(readings.frame)
        reading = SensorReading(scan_id=scan.scan_id, pose=self.pose, error_cells2=self.error_cells2,
                                points_robot_m=scan.points_robot_m, occupied=scan.occupied)
        cells = self.local_map.integrate(reading, error_scale=self.config.economy.emax)
        if self.member is not None:
            self.member.add_scan(scan.scan_id, self.pose, self.cov, cells)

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

    async def _send_outbox(self, ctx: RobotContext) -> None:
        """What behaviours asked to tell others (they do no I/O themselves)."""
        for key, message in ctx.outbox:
            if isinstance(message, BlockedReport):  # robot_core names the queue; the key carries our id
                key = keys.map_blocked(self.id)
            expected = CoalitionReceipt if isinstance(message, (Proposal, Bid, LeaveRequest)) else Ack
            try:
                await self.bus.ask(key, message, expected=expected, timeout_s=self.config.ask_timeout_s)
            except BusError as exc:
                log.info("%s: could not send %s (%s)", self.id, key, exc)
        ctx.outbox.clear()

    def _standing(self) -> frozenset[str]:
        """The other robots that stand still: stopped for good, or a supervisor at its post."""
        return frozenset(rid for rid, s in self.team_states.items()
                         if rid != self.id and (s.stopped or s.is_at_destination))

    async def _team(self) -> list[tuple[str, float, float]]:
        try:
            team = await self.bus.ask(keys.TEAM, TeamRequest(rid=self.id), expected=TeamState,
                                      timeout_s=self.config.ask_timeout_s)
        except BusError:
            return []
        gone = set(team.gone)
        usable = [s for s in team.robots if s.rid not in gone and self._usable(s)]
        self.team_states = {s.rid: s for s in usable}
        return [(s.rid, s.pose.x_m, s.pose.y_m) for s in usable if s.rid != self.id]

    def _usable(self, state: RobotState) -> bool:
        """Whether a team entry can be planned around: a finite position on (or just off) the floor."""
        assert self.geometry is not None
        lo, hi = -TEAM_MARGIN_M, self.geometry.env_m + TEAM_MARGIN_M
        x_m, y_m = state.pose.x_m, state.pose.y_m
        if math.isfinite(x_m) and math.isfinite(y_m) and lo <= x_m <= hi and lo <= y_m <= hi:
            return True
        log.debug("%s: ignoring the team entry of %s at (%g, %g) m", self.id, state.rid, x_m, y_m)
        return False

    # ------------------------------------------------------------ offloading

    @property
    def offloaded(self) -> int:
        return self.pool.offloaded

    @property
    def computed_locally(self) -> int:
        return self.pool.computed_locally

    def figures(self) -> dict[str, float]:
        figures = {"tick": float(self.tick), "error_cells2": self.error_cells2 if self.geometry else 0.0,
                   "revenue": self.revenue, "battery": self.battery, "moves": float(self.moves),
                   "unacked": float(len(self.unacked))}
        return figures | self.pool.figures()

    def labels(self) -> dict[str, str]:
        return {"behaviour": self.control.top.name, "stop_reason": self.stopped_reason}

    # ------------------------------------------------------------ state

    def state(self) -> RobotState:
        top = self.control.top
        target = top.navigation.target_point if top.name != "AVAILABLE" else None
        return RobotState(rid=self.id, tick=self.tick, pose=pose_data(self.pose),
                          cov_xy_m2=np.asarray(self.cov, dtype=np.float64), error_cells2=self.error_cells2,
                          behaviour=top.name, target=target, battery=self.battery, revenue=self.revenue,
                          moves=self.moves, plan_m=list(top.data.get("path", [])),
                          is_at_destination=self.at_destination,
                          coalition=self.member.coalition.coalition_id if self.member and self.member.coalition
                          else None,
                          stopped=bool(self.stopped_reason), stop_reason=self.stopped_reason,
                          incarnation=self.incarnation)

    async def _report(self) -> None:
        state = self.state()
        try:
            await self.bus.ask(keys.team_report(self.id), state, expected=Ack, timeout_s=self.config.ask_timeout_s)
        except BusError as exc:
            log.debug("%s: state report failed: %s", self.id, exc)
        self.bus.publish(keys.robot_state(self.id), state)

    async def hand_in(self, tick: int) -> None:
        """End of mission: offer the current local map and everything unacknowledged."""
        self.tick = tick
        if self.local_map is not None:
            self._submit_local_map()
            self.local_map = LocalMap.from_base(self.local_map.geometry, self.local_map.index,
                                                self.local_map.grid)
        for seq in sorted(self.unacked):
            self.unacked[seq] = (-1, self.unacked[seq][1])
        await self._resend_unacked()
        if self.config.lockstep:
            self.bus.publish(keys.clock_done(self.id), ClockDone(actor=self.id, tick=tick))

    async def on_stop(self) -> None:
        # Running free there is no final tick: hand in what is unsold, if the aggregator is there.
        if not self.config.lockstep and self.local_map is not None and not self.bus.closed:
            try:
                await asyncio.wait_for(self.hand_in(self.tick), timeout=self.config.ask_timeout_s * 2)
            except TimeoutError:
                log.warning("%s: final submissions timed out", self.id)
