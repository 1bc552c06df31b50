"""The recorder actor: subscribes to robot, sensor and metric keys and logs them to Rerun.

On a ``tick`` timeline it logs the global map as an image (every
``map_every`` ticks and at the end), true and estimated poses with covariance
ellipses, targets, true paths, each robot's behaviour, revenue, battery and
error, footprint scans, camera frames and the mission metrics. It only reads the bus; the
logging itself is :mod:`agents.recording`.
"""

from __future__ import annotations

import asyncio
import logging
import math

import numpy as np

from agents.recording import Recording
from agents.runtime import keys
from agents.runtime.actor import Actor
from agents.runtime.bus import Bus, BusError
from schemas.common import Ack, ClockTick, Metrics, PoseData
from schemas.mapping import MapAreaRequest, MapPatch
from schemas.robot import CameraFrame, FootprintScan, RobotState, TruePose
from schemas.sim import WorldTruth

log = logging.getLogger(__name__)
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
        """Set whenever a camera frame has been logged (for whoever waits on the recording)."""
        self.paths: dict[str, list[tuple[float, float]]] = {}
        self.had_target: set[str] = set()
        self.true_poses: dict[str, PoseData] = {}
        self.had_plan: set[str] = set()
        self.last_tick = 0
        self.logged_maps = 0

    async def on_start(self) -> None:
        try:
            truth = await self.bus.ask(keys.WORLD_TRUTH, Ack(), expected=WorldTruth, timeout_s=5.0)
            self.recording.log_floor(truth.occupied, cell_m=truth.cell_m)
        except BusError:
            # A real deployment has no ground truth: set the frame from the map size.
            self.recording.set_frame(cell_m=self.cell_m, height_cells=self.env_cells)
        b = self.bus
        b.subscribe(keys.ALL_ROBOT_STATES, self._state, expected=RobotState)
        b.subscribe(keys.ALL_ROBOT_TRUTHS, self._truth, expected=TruePose)
        if self.log_scans:
            b.subscribe(keys.ALL_FOOTPRINTS, self._scan, expected=FootprintScan)
        if self.log_frames:
            b.subscribe(keys.robot_sensor("*", "camera"), self._frame, expected=CameraFrame)
        b.subscribe(keys.METRICS, self._metrics, expected=Metrics)
        b.subscribe(keys.CLOCK_TICK, self._tick, expected=ClockTick)

    async def _state(self, _key: str, s: RobotState) -> None:
        r = self.recording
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

    async def _frame(self, _key: str, frame: CameraFrame) -> None:
        self.recording.log_camera(frame.tick, frame.rid, frame.rgb)
        self.frames_logged += 1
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
        if self.map_every and t.tick % self.map_every == 0:
            await self.log_map(t.tick)

    async def log_map(self, tick: int) -> None:
        side = self.env_cells
        try:
            patch = await self.bus.ask(keys.MAP_AREA, MapAreaRequest(ix0=0, iy0=0, ix1=side, iy1=side),
                                       expected=MapPatch, timeout_s=5.0)
        except BusError as exc:
            log.info("recorder: no map at tick %d: %s", tick, exc)
            return
        self.recording.log_map(tick, patch.cells)
        self.logged_maps += 1
