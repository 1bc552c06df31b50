"""The world actor (sim only): ground truth behind the simulated drivers (4.2.1, App. C).

It holds the floor, every robot's true pose and the calibrated motion model.
Drivers ask it to spawn a robot (initial poses are known), to capture (the
ideal footprint sensor, or with ``sensor="camera"`` a rendered camera frame
showing the floor and the other robots, plus a compass reading and the odometry
of the last move; with the ideal sensor also the other robots in view, as noisy
relative observations — a camera's robots find each other in the frames) and to
move. In lockstep, a move requested during tick k is staged and executed at the
barrier in robot-id order, so captures during tick k all see the poses
committed at the end of tick k−1. Running free, moves execute at once.

Noise comes from one generator per robot, seeded from the mission seed and the
robot id, so it does not depend on the order in which messages arrive; camera
noise from a second one per robot, so a camera run moves exactly like an ideal
one with the same seed.
"""

from __future__ import annotations

import logging
import zlib
from dataclasses import dataclass, field

import numpy as np

from agora.agents.runtime import keys
from agora.agents.runtime.actor import Actor
from agora.agents.runtime.transport import Bus
from agora.robot_core.geometry import Pose
from agora.robot_core.loop_closing import relative_pose
from agora.robot_core.motion import MotionParams, Move
from agora.schemas import defaults
from agora.schemas.common import Ack, CommitRequest, ErrorReply
from agora.robot_core.vision.camera import CameraModel
from agora.robot_core.vision.robot_faces import RobotBox
from agora.schemas.robot import CameraFrame, CompassReading, FootprintScan, OdometryReading, TruePose
from agora.schemas.sim import CaptureReply, CaptureRequest, MoveRequest, SpawnReply, SpawnRequest, WorldTruth
from agora.robot_core.wire import pose_data
from agora.sim.appearance import Scene
from agora.sim.camera import render_frame
from agora.sim.floors import Floor, start_poses
from agora.sim.footprint import footprint_reading
from agora.sim.sightings import sightings, visible
from agora.sim.motion import compass_reading, resolve_contact, sample_move

log = logging.getLogger(__name__)


VISIT_CELL_M = 0.1
SENSORS = defaults.SENSORS
"""What a capture reads: the ideal footprint sensor, or rendered camera frames."""


def robot_seed(seed: int, rid: str) -> list[int]:
    """A seed for one robot's generator that does not depend on spawn order."""
    return [seed, zlib.crc32(rid.encode())]


SCAN_SLOT_SHIFT = 24
"""A scan id is ``slot << 24 | n``: the robot's place among the sorted robot ids, then its n-th scan."""


def true_paths(truth: WorldTruth) -> dict[str, list[tuple[float, float]]]:
    """Each robot's true path [m] through the poses of its scans, in the order it took them."""
    rids = sorted(truth.poses)
    paths: dict[str, list[tuple[float, float]]] = {rid: [] for rid in rids}
    for scan_id in sorted(truth.scan_poses):
        slot = scan_id >> SCAN_SLOT_SHIFT
        if slot < len(rids):
            pose = truth.scan_poses[scan_id]
            paths[rids[slot]].append((pose.x_m, pose.y_m))
    return paths

@dataclass
class TrueRobot:
    pose: Pose
    rng: np.random.Generator
    slot: int
    sight_rng: np.random.Generator = field(default_factory=lambda: np.random.default_rng(0))
    """Noise of this robot's relative observations: a generator of its own, so sightings
    leave the motion and compass noise as they were."""
    camera_rng: np.random.Generator | None = None
    """Pixel noise of this robot's camera (sensor 'camera' only)."""
    scans: int = 0
    moves: int = 0
    last_move: Move | None = None
    contact: bool = False
    visited: set[int] = field(default_factory=set)
    """Coarse cells (VISIT_CELL_M) the true path has passed through, for the dispersion metric."""


@dataclass
class WorldState:
    """Pure-ish ground truth, separated from the actor for tests and metrics."""

    floor: Floor
    motion: MotionParams
    robots: dict[str, TrueRobot] = field(default_factory=dict)
    scan_poses: dict[int, Pose] = field(default_factory=dict)
    relative_cov_m2: np.ndarray | None = None
    """Noise of robots' relative observations of each other (5.2.1); None: report no sightings. Only the
    ideal sensor reports them: with the camera, robots find each other in their frames themselves."""
    sightings_given: int = 0
    """Sightings handed out with captures so far."""
    in_view: dict[tuple[str, str], int] = field(default_factory=dict)
    """Camera sensor: (observer, observed) → captures in which the observed robot truly was in view (what the
    ideal sensor would have reported), to score the robots' detector against."""
    true_relative: dict[tuple[int, str], Pose] = field(default_factory=dict)
    """Camera sensor: (scan id, observed) → the observed robot's true pose in the observer's frame, for every
    robot truly in view of a capture."""
    sensor: str = "ideal"
    """'ideal' (footprint scans) or 'camera' (rendered frames)."""
    scene: Scene | None = None
    """The floor dressed for the camera (sensor 'camera')."""
    camera: CameraModel | None = None
    """Every robot's camera (sensor 'camera')."""

    @classmethod
    def create(cls, floor: Floor, motion: MotionParams, robot_ids: list[str], *, seed: int,
               sensor: str = "ideal", relative_cov_m2: np.ndarray | None = None,
               together_m: float | None = None) -> WorldState:
        if sensor not in SENSORS:
            raise ValueError(f"sensor must be one of {', '.join(SENSORS)}, got {sensor!r}")
        rng = np.random.default_rng([seed, 0x5747])
        poses = start_poses(floor, len(robot_ids), rng, radius_m=motion.body_radius_m, clearance_m=0.3,
                            together_m=together_m)
        camera = sensor == "camera"
        robots = {rid: TrueRobot(pose=pose, rng=np.random.default_rng(robot_seed(seed, rid)), slot=slot,
                                 sight_rng=np.random.default_rng([*robot_seed(seed, rid), 0x5167]),
                                 camera_rng=np.random.default_rng(robot_seed(seed, rid) + [0xCA3]) if camera else None)
                  for slot, (rid, pose) in enumerate(zip(sorted(robot_ids), poses, strict=True))}
        if not camera:
            return cls(floor=floor, motion=motion, robots=robots, relative_cov_m2=relative_cov_m2)
        return cls(floor=floor, motion=motion, robots=robots, relative_cov_m2=relative_cov_m2, sensor=sensor,
                   scene=Scene.create(floor, seed=seed, robot_box=RobotBox.from_motion(motion)),
                   camera=CameraModel.from_motion(motion))

    def capture(self, rid: str, tick: int) -> CaptureReply:
        robot = self.robots[rid]
        m = self.motion
        scan_id = (robot.slot << SCAN_SLOT_SHIFT) | robot.scans
        robot.scans += 1
        self.scan_poses[scan_id] = robot.pose
        scan, frame = None, None
        if self.scene is not None and self.camera is not None and robot.camera_rng is not None:
            others = {other: r.pose for other, r in self.robots.items() if other != rid}
            image = render_frame(self.scene, robot.pose, camera=self.camera, tick=tick, rng=robot.camera_rng,
                                 robots=others)
            frame = CameraFrame(rid=rid, tick=tick, scan_id=scan_id, rgb=image.rgb)
        else:
            points, occupied = footprint_reading(self.floor, robot.pose, near_m=m.camera_near_m,
                                                 far_m=m.camera_far_m, fov_rad=m.camera_fov_rad,
                                                 sample_m=self.floor.cell_m / 2)
            scan = FootprintScan(rid=rid, tick=tick, scan_id=scan_id, points_robot_m=points.astype(np.float32),
                                 occupied=occupied.astype(bool))
        compass = compass_reading(robot.pose.theta_rad, robot.rng, sigma_rad=m.compass_sigma_rad)
        last = robot.last_move
        seen = []
        if self.relative_cov_m2 is not None and frame is not None:
            for other in visible(self.floor, robot.pose, {o: r.pose for o, r in self.robots.items() if o != rid},
                                 motion=m):
                self.in_view[(rid, other)] = self.in_view.get((rid, other), 0) + 1
                self.true_relative[(scan_id, other)] = relative_pose(robot.pose, self.robots[other].pose)
        if self.relative_cov_m2 is not None and frame is None:
            others = {other: r.pose for other, r in self.robots.items() if other != rid}
            seen = sightings(self.floor, robot.pose, others, motion=m, relative_cov_m2=self.relative_cov_m2,
                             rng=robot.sight_rng)
            self.sightings_given += len(seen)
        return CaptureReply(
            scan=scan,
            frame=frame,
            compass=CompassReading(rid=rid, tick=tick, theta_rad=compass),
            odometry=OdometryReading(rid=rid, tick=tick, kind=last.kind if last else "none",
                                     direction=last.direction if last else 0,
                                     burst_us=last.burst_us if last else 0, contact=robot.contact),
            sightings=seen,
        )

    def execute(self, rid: str, move: Move | None) -> None:
        """Move one robot with noise, stopping at contact with walls or other robots."""
        robot = self.robots[rid]
        robot.last_move, robot.contact = move, False
        if move is None:
            return
        intended = sample_move(self.motion, robot.pose, move, robot.rng)
        others = [(r.pose.x_m, r.pose.y_m) for other, r in self.robots.items() if other != rid]
        robot.pose, robot.contact = resolve_contact(self.floor, robot.pose, intended,
                                                    radius_m=self.motion.body_radius_m, others=others,
                                                    other_radius_m=self.motion.body_radius_m)
        robot.moves += 1
        robot.visited.add(self.visit_cell(robot.pose))

    def visit_cell(self, pose: Pose) -> int:
        side = int(np.ceil(self.floor.size_cells * self.floor.cell_m / VISIT_CELL_M))
        return int(pose.y_m // VISIT_CELL_M) * side + int(pose.x_m // VISIT_CELL_M)

    def truth(self) -> WorldTruth:
        return WorldTruth(occupied=np.asarray(self.floor.occupied, dtype=bool), cell_m=self.floor.cell_m,
                          poses={rid: pose_data(r.pose) for rid, r in self.robots.items()},
                          scan_poses={sid: pose_data(p) for sid, p in self.scan_poses.items()},
                          moves={rid: r.moves for rid, r in self.robots.items()},
                          visited={rid: sorted(r.visited) for rid, r in self.robots.items()})


class WorldActor(Actor):
    kind = "world"

    def __init__(self, bus: Bus, state: WorldState, *, lockstep: bool, actor_id: str = "world") -> None:
        super().__init__(bus, actor_id)
        self.state = state
        self.lockstep = lockstep
        self.staged: dict[str, Move | None] = {}
        self.committed_tick = 0
        self.last_tick: dict[str, int] = {}
        """The latest tick each robot asked about in its current run (a spawn starts a run)."""

    async def on_start(self) -> None:
        # world/{rid}/...: a request naming another robot than its key is refused as forged, and each robot
        # has its own budget (the robot id is chunk 1 of the key; issue 26, point 7).
        self.bus.queryable(keys.world_request("*", "spawn"), self._spawn, expected=SpawnRequest, sender="rid",
                           client_chunk=1)
        self.bus.queryable(keys.world_request("*", "capture"), self._capture, expected=CaptureRequest, sender="rid",
                           client_chunk=1)
        self.bus.queryable(keys.world_request("*", "move"), self._move, expected=MoveRequest, sender="rid",
                           client_chunk=1)
        self.bus.queryable(keys.WORLD_TRUTH, self._truth)
        self.bus.queryable(keys.clock_commit(self.id), self._commit, expected=CommitRequest)

    def _known(self, rid: str) -> ErrorReply | None:
        if rid not in self.state.robots:
            return ErrorReply(code="unknown_robot", message=f"no robot {rid!r} in this world", field="rid")
        return None

    def _in_order(self, rid: str, tick: int) -> ErrorReply | None:
        """A robot's ticks never go backwards within one run."""
        last = self.last_tick.get(rid, 0)
        if tick < last:
            return ErrorReply(code="backwards", message=f"tick {tick} of {rid} is below its latest {last}",
                              field="tick")
        self.last_tick[rid] = tick
        return None

    async def _spawn(self, _key: str, request: SpawnRequest) -> SpawnReply | ErrorReply:
        error = self._known(request.rid)
        if error:
            return error
        self.last_tick.pop(request.rid, None)
        return SpawnReply(pose=pose_data(self.state.robots[request.rid].pose),
                          env_cells=self.state.floor.size_cells, cell_m=self.state.floor.cell_m)

    async def _capture(self, _key: str, request: CaptureRequest) -> CaptureReply | ErrorReply:
        return self._known(request.rid) or self._in_order(request.rid, request.tick) \
            or self.state.capture(request.rid, request.tick)

    async def _move(self, _key: str, request: MoveRequest) -> Ack | ErrorReply:
        error = self._known(request.rid) or self._in_order(request.rid, request.tick)
        if error:
            return error
        if request.kind == "rotate":
            move = Move.rotate(request.direction)
        elif request.kind == "forward":
            if request.burst_us > self.state.motion.max_burst_us:
                return ErrorReply(code="invalid", message=f"burst {request.burst_us} us is above the robot's "
                                  f"maximum {self.state.motion.max_burst_us}", field="burst_us")
            move = Move.forward(request.burst_us)
        else:
            return ErrorReply(code="invalid", message=f"unknown move kind {request.kind!r}", field="kind")
        if self.lockstep:
            self.staged[request.rid] = move
            return Ack(detail="staged")
        self.state.execute(request.rid, move)
        self._publish_truth(request.rid, request.tick)
        return Ack(detail="executed")

    async def _truth(self, _key: str, _request: object) -> WorldTruth:
        return self.state.truth()

    async def _commit(self, _key: str, request: CommitRequest) -> Ack | ErrorReply:
        if request.tick < self.committed_tick:
            return ErrorReply(code="backwards", message=f"commit of tick {request.tick}: tick "
                              f"{self.committed_tick} is committed already", field="tick")
        if request.tick == self.committed_tick and request.tick > 0:
            return Ack(detail=f"committed {request.tick} already")  # a repeated commit changes nothing
        self.committed_tick = request.tick
        # Canonical order: robot id. A robot that asked for no move this tick idles.
        for rid in sorted(self.state.robots):
            self.state.execute(rid, self.staged.get(rid))
        self.staged.clear()
        for rid in sorted(self.state.robots):
            self._publish_truth(rid, request.tick)
        return Ack(detail=f"committed {request.tick}")

    def _publish_truth(self, rid: str, tick: int) -> None:
        self.bus.publish(keys.robot_truth(rid), TruePose(rid=rid, tick=tick,
                                                         pose=pose_data(self.state.robots[rid].pose)))
