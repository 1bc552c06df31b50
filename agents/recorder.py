"""The recorder actor: subscribes to robot, sensor and metric keys and logs them to Rerun.

On a ``tick`` timeline it logs the global map as an image (every
``map_every`` ticks and at the end), true and estimated poses with covariance
ellipses, targets, true paths, each robot's behaviour, revenue, battery and
error, footprint scans, camera frames, compass and odometry readings and the mission metrics. It only reads the bus; the
logging itself is :mod:`agents.recording`. Given a ``bag``, it writes the map, poses, paths and metrics to a
ROS 2 bag as well (:mod:`agents.bag`).
"""

from __future__ import annotations

import asyncio
import logging
import math
from pathlib import Path

import numpy as np

from agora.agents.bag import MissionBag
from agora.agents.recording import Recording
from agora.agents.runtime import keys
from agora.agents.runtime.actor import Actor
from agora.agents.runtime.transport import Bus, BusError
from agora.schemas.common import Ack, ClockTick, Metrics, PoseData
from agora.schemas.mapping import MapAreaRequest, MapPatch
from agora.schemas.coalition import CoalitionEvent
from agora.schemas.robot import (
    CameraFrame,
    CompassReading,
    FootprintScan,
    LoopCloseReport,
    OdometryReading,
    RobotState,
    TruePose,
)
from agora.schemas.sim import WorldTruth

log = logging.getLogger(__name__)
AFTER_TICKS = 2
"""A loop close's updated maps are committed at the barrier: the map "after" is logged this many ticks later."""
TARGET_SIZE_M = 0.28


def _describe(event: CoalitionEvent) -> str:
    """One line for the market log: who won an auction for what, or why a coalition ended."""
    explorers = ", ".join(event.members) or "no explorer"
    if event.kind in ("formed", "joined"):
        return f"coalition {event.coalition_id} {event.kind}: {event.supervisor} supervises {explorers}"
    if event.kind == "unfilled":
        return f"auction {event.coalition_id} closed without a coalition ({event.reason})"
    return f"coalition {event.coalition_id} {event.kind}: {event.reason}" + (f" ({event.cause})" if event.cause else "")


class Recorder(Actor):
    kind = "recorder"

    def __init__(self, bus: Bus, recording: Recording, *, env_cells: int, cell_m: float, map_every: int = 10,
                 actor_id: str = "recorder", log_scans: bool = True, log_frames: bool = True,
                 bag_path: Path | None = None, origin_m: tuple[float, float] = (0.0, 0.0)) -> None:
        """bag_path: also write a ROS 2 bag there (opened on start, finished on stop); origin_m: where the
        grid's corner lies in the map frame (a ROS floor's origin)."""
        super().__init__(bus, actor_id, mailbox_size=4096)
        self.recording = recording
        self.bag_path = bag_path
        self.origin_m = origin_m
        self.bag: MissionBag | None = None
        self.env_cells = env_cells
        self.cell_m = cell_m
        self.map_every = map_every
        self.log_scans = log_scans
        self.log_frames = log_frames
        self.frames_logged = 0
        self.frame_logged = asyncio.Event()
        """Set whenever a camera frame or a compass or odometry reading has been logged (for whoever waits)."""
        self.readings_logged = 0
        """Compass and odometry readings logged."""
        self.paths: dict[str, list[tuple[float, float]]] = {}
        self.had_target: set[str] = set()
        self.true_poses: dict[str, PoseData] = {}
        self.had_plan: set[str] = set()
        self.last_tick = 0
        self.logged_maps = 0
        self.estimated: dict[str, tuple[float, float]] = {}
        self.coalitions: dict[str, CoalitionEvent] = {}
        self.revenue: dict[str, float] = {}
        """Each robot's revenue as last reported: what it earned since is a sale."""
        self.maps_after: list[tuple[int, str]] = []
        """(tick, entity): global maps to log once a loop close's updated maps are committed (fig. 5.8)."""

    async def on_start(self) -> None:
        if self.bag_path is not None:
            self.bag = MissionBag(self.bag_path, cell_m=self.cell_m, origin_m=self.origin_m)
        try:
            truth = await self.bus.ask(keys.WORLD_TRUTH, Ack(), expected=WorldTruth, timeout_s=5.0)
            self.recording.log_floor(truth.occupied, cell_m=truth.cell_m)
            for rid, pose in sorted(truth.poses.items()):  # every robot on the floor from the first tick
                self.recording.log_pose(0, rid, kind="true", x_m=pose.x_m, y_m=pose.y_m, theta_rad=pose.theta_rad)
        except BusError:
            # A real deployment has no ground truth: set the frame from the map size.
            self.recording.set_frame(cell_m=self.cell_m, height_cells=self.env_cells)
        b = self.bus
        # Samples on robots/{rid}/... naming another robot are dropped and counted (bus.forged).
        b.subscribe(keys.ALL_ROBOT_STATES, self._state, expected=RobotState, sender="rid")
        b.subscribe(keys.ALL_ROBOT_TRUTHS, self._truth, expected=TruePose, sender="rid")
        if self.log_scans:
            b.subscribe(keys.ALL_FOOTPRINTS, self._scan, expected=FootprintScan, sender="rid")
        if self.log_frames:
            b.subscribe(keys.robot_sensor("*", "camera"), self._frame, expected=CameraFrame, sender="rid")
        b.subscribe(keys.robot_sensor("*", "compass"), self._compass, expected=CompassReading, sender="rid")
        b.subscribe(keys.robot_sensor("*", "odometry"), self._odometry, expected=OdometryReading, sender="rid")
        b.subscribe(keys.METRICS, self._metrics, expected=Metrics)
        b.subscribe(keys.CLOCK_TICK, self._tick, expected=ClockTick)
        b.subscribe(keys.COALITION_EVENTS, self._coalition, expected=CoalitionEvent)
        b.subscribe(keys.ALL_LOOP_CLOSES, self._loop_close, expected=LoopCloseReport, sender="rid")

    async def on_stop(self) -> None:
        if self.bag is not None:
            self.bag.close()

    async def _state(self, _key: str, s: RobotState) -> None:
        r = self.recording
        self.estimated[s.rid] = (s.pose.x_m, s.pose.y_m)
        if s.coalition in self.coalitions:
            self._log_coalition(s.tick, self.coalitions[s.coalition])
        r.log_pose(s.tick, s.rid, kind="estimated", x_m=s.pose.x_m, y_m=s.pose.y_m, theta_rad=s.pose.theta_rad,
                   cov_xy_m2=s.cov_xy_m2)
        if self.bag is not None:
            self.bag.estimated_pose(s.tick, s.rid, x_m=s.pose.x_m, y_m=s.pose.y_m, theta_rad=s.pose.theta_rad,
                                    cov_xy_m2=s.cov_xy_m2)
        r.log_robot_status(s.tick, s.rid, behaviour=s.behaviour, revenue=s.revenue, battery=s.battery,
                           error_cells2=s.error_cells2)
        earned = s.revenue - self.revenue.get(s.rid, 0.0)
        self.revenue[s.rid] = s.revenue
        if earned > 0:
            r.log_sale(s.tick, s.rid, revenue=earned, total=s.revenue)
        if s.plan_m or s.rid in self.had_plan:
            r.log_plan(s.tick, s.rid, [tuple(p) for p in s.plan_m])
            (self.had_plan.add if s.plan_m else self.had_plan.discard)(s.rid)
        if s.target is not None:
            r.log_target(s.tick, s.rid, x_m=s.target[0], y_m=s.target[1], size_m=TARGET_SIZE_M)
            self.had_target.add(s.rid)
        elif s.rid in self.had_target:
            r.clear_target(s.tick, s.rid)
            self.had_target.discard(s.rid)

    async def _truth(self, _key: str, t: TruePose) -> None:
        r = self.recording
        r.log_pose(t.tick, t.rid, kind="true", x_m=t.pose.x_m, y_m=t.pose.y_m, theta_rad=t.pose.theta_rad)
        if self.bag is not None:
            self.bag.true_pose(t.tick, t.rid, x_m=t.pose.x_m, y_m=t.pose.y_m, theta_rad=t.pose.theta_rad)
        self.true_poses[t.rid] = t.pose
        path = self.paths.setdefault(t.rid, [])
        if not path or path[-1] != (t.pose.x_m, t.pose.y_m):
            path.append((t.pose.x_m, t.pose.y_m))
            r.log_path(t.tick, t.rid, path)

    async def _scan(self, _key: str, scan: FootprintScan) -> None:
        # A scan is taken at the pose committed at the end of the previous tick: show it there.
        pose = self.true_poses.get(scan.rid)
        if pose is None:
            return
        c, s = math.cos(pose.theta_rad), math.sin(pose.theta_rad)
        pts = scan.points_robot_m.astype(np.float64)
        world = np.column_stack([pose.x_m + pts[:, 0] * c - pts[:, 1] * s, pose.y_m + pts[:, 0] * s + pts[:, 1] * c])
        self.recording.log_scan(scan.tick, scan.rid, world, scan.occupied)

    async def _coalition(self, _key: str, event: CoalitionEvent) -> None:
        self.recording.log_market_event(event.tick, _describe(event))
        if event.kind in ("formed", "joined", "left"):
            self.coalitions[event.coalition_id] = event
            self._log_coalition(event.tick, event)
        elif event.kind == "dissolved":
            self.coalitions.pop(event.coalition_id, None)
            self.recording.clear_coalition(event.tick, event.coalition_id)

    def _log_coalition(self, tick: int, c: CoalitionEvent) -> None:
        if c.supervisor not in self.estimated:
            return
        self.recording.log_coalition(tick, c.coalition_id, supervisor_m=self.estimated[c.supervisor],
                                     explorers_m=[self.estimated[m] for m in c.members if m in self.estimated],
                                     centre_m=(c.region.centre_x_m, c.region.centre_y_m),
                                     side_m=c.region.side_cells * self.cell_m)

    async def _loop_close(self, _key: str, report: LoopCloseReport) -> None:
        self.recording.log_loop_close(
            report.tick, report.rid, before_m=list(report.path_before_m), after_m=list(report.path_after_m),
            message=f"{report.rid} closed its loop on {report.supervisor}: error {report.error_before_cells2:.1f} -> "
                    f"{report.error_after_cells2:.1f} cells^2, {report.scans} scans, {report.maps} maps resubmitted")
        # Fig. 5.8: the global map before the updated maps are committed, and after.
        n = len(self.maps_after)
        await self.log_map(report.tick, entity=f"loop_closes/{n}/map_before")
        self.maps_after.append((report.tick + AFTER_TICKS, f"loop_closes/{n}/map_after"))

    async def _frame(self, _key: str, frame: CameraFrame) -> None:
        self.recording.log_camera(frame.tick, frame.rid, frame.rgb)
        self.frames_logged += 1
        self.frame_logged.set()

    async def _compass(self, _key: str, c: CompassReading) -> None:
        self.recording.log_compass(c.tick, c.rid, theta_rad=c.theta_rad)
        self.readings_logged += 1
        self.frame_logged.set()

    async def _odometry(self, _key: str, o: OdometryReading) -> None:
        self.recording.log_odometry(o.tick, o.rid, kind=o.kind, direction=o.direction, burst_us=o.burst_us,
                                    contact=o.contact)
        self.readings_logged += 1
        self.frame_logged.set()

    async def _metrics(self, _key: str, m: Metrics) -> None:
        tick = int(m.values.get("tick", self.last_tick))
        self._log_metrics(tick, m.values)
        await self.log_map(tick)

    async def finish(self, tick: int, metrics: dict[str, float]) -> None:
        """Log the final figures and map; everything queued before this call is logged first."""
        self._log_metrics(tick, metrics)
        await self.log_map(tick)

    def _log_metrics(self, tick: int, values: dict[str, float]) -> None:
        figures = {k: v for k, v in values.items() if k != "tick"}
        self.recording.log_metrics(tick, figures)
        if self.bag is not None:
            self.bag.metrics(tick, figures)

    async def _tick(self, _key: str, t: ClockTick) -> None:
        self.last_tick = t.tick
        for due, entity in [m for m in self.maps_after if m[0] <= t.tick]:
            self.maps_after.remove((due, entity))
            await self.log_map(t.tick, entity=entity)
        if self.map_every and t.tick % self.map_every == 0:
            await self.log_map(t.tick)

    async def log_map(self, tick: int, *, entity: str = "world/map") -> None:
        side = self.env_cells
        try:
            patch = await self.bus.ask(keys.MAP_AREA, MapAreaRequest(ix0=0, iy0=0, ix1=side, iy1=side),
                                       expected=MapPatch, timeout_s=5.0)
        except BusError as exc:
            log.info("recorder: no map at tick %d: %s", tick, exc)
            return
        self.recording.log_map(tick, patch.cells, entity=entity)
        if self.bag is not None and entity == "world/map":
            self.bag.occupancy_map(tick, patch.cells)
        self.logged_maps += 1
