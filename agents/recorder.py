"""The recorder actor: subscribes to robot, sensor and metric keys and logs them to Rerun.

On a ``tick`` timeline it logs the global map as an image (every
``map_every`` ticks and at the end), true and estimated poses with covariance
ellipses, targets, true paths, each robot's behaviour, revenue, battery and
error, footprint scans, camera frames, compass and odometry readings and the mission metrics. It only reads the bus; the
logging itself is :mod:`agents.recording`.
"""

from __future__ import annotations

import asyncio
import logging
import math

import numpy as np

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


class Recorder(Actor):
    kind = "recorder"

    def __init__(self, bus: Bus, recording: Recording, *, env_cells: int, cell_m: float, map_every: int = 10,
                 actor_id: str = "recorder", log_scans: bool = True, log_frames: bool = True) -> None:
        super().__init__(bus, actor_id, mailbox_size=4096)
        self.recording = recording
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
        self.maps_after: list[tuple[int, str]] = []
        """(tick, entity): global maps to log once a loop close's updated maps are committed (fig. 5.8)."""

    async def on_start(self) -> None:
        try:
            truth = await self.bus.ask(keys.WORLD_TRUTH, Ack(), expected=WorldTruth, timeout_s=5.0)
            self.recording.log_floor(truth.occupied, cell_m=truth.cell_m)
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

    async def _state(self, _key: str, s: RobotState) -> None:
        r = self.recording
        self.estimated[s.rid] = (s.pose.x_m, s.pose.y_m)
        if s.coalition in self.coalitions:
            self._log_coalition(s.tick, self.coalitions[s.coalition])
        r.log_pose(s.tick, s.rid, kind="estimated", x_m=s.pose.x_m, y_m=s.pose.y_m, theta_rad=s.pose.theta_rad,
                   cov_xy_m2=s.cov_xy_m2)
        r.log_robot_status(s.tick, s.rid, behaviour=s.behaviour, revenue=s.revenue, battery=s.battery,
                           error_cells2=s.error_cells2)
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
        self.recording.log_metrics(tick, {k: v for k, v in m.values.items() if k != "tick"})
        await self.log_map(tick)

    async def finish(self, tick: int, metrics: dict[str, float]) -> None:
        """Log the final figures and map; everything queued before this call is logged first."""
        self.recording.log_metrics(tick, {k: v for k, v in metrics.items() if k != "tick"})
        await self.log_map(tick)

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
        self.logged_maps += 1
