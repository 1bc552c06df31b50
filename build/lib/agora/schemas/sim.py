"""What the simulator's driver asks the world (sim only)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agora.schemas.codec import message, spec
from agora.schemas.common import PoseData
from agora.schemas.robot import CameraFrame, CompassReading, FootprintScan, OdometryReading, RobotSighting


@message
@dataclass(frozen=True)
class SpawnRequest:
    """A robot joins the world and asks where it starts (initial poses are known)."""

    rid: str = spec("robot id")


@message
@dataclass(frozen=True)
class SpawnReply:
    """The robot's known start pose."""

    pose: PoseData = spec("start pose")
    env_cells: int = spec("environment side [cells]", lo=1)
    cell_m: float = spec("cell size [m]", lo=1e-4)


@message
@dataclass(frozen=True)
class MoveRequest:
    """Staged during a tick, executed at the barrier in robot-id order."""

    rid: str = spec("robot id")
    tick: int = spec("tick", lo=0)
    kind: str = spec("'rotate' or 'forward'")
    direction: int = spec("+1 left, -1 right (rotate) or 0 (forward)", lo=-1, hi=1)
    burst_us: int = spec("forward motor burst [us]", lo=0, hi=10_000_000)


@message
@dataclass(frozen=True)
class CaptureRequest:
    """Read the sensors at the pose committed at the end of the last tick."""

    rid: str = spec("robot id")
    tick: int = spec("tick", lo=0)


@message
@dataclass(frozen=True)
class CaptureReply:
    """All the driver readings of one iteration."""

    scan: FootprintScan | None = spec("footprint scan of the ideal sensor; None when the world renders frames")
    compass: CompassReading = spec("compass")
    odometry: OdometryReading = spec("the last move as commanded, and whether it hit something")
    frame: CameraFrame | None = spec("camera frame, when the world renders them (sensor 'camera')", default=None)
    sightings: list[RobotSighting] = spec("other robots in view, with the relative-localisation noise of 5.2.1",
                                          default_factory=list)


@message
@dataclass(frozen=True)
class WorldTruth:
    """Ground truth for metrics: the floor, true poses, true pose of every scan."""

    occupied: np.ndarray = spec("floor occupancy [iy, ix]", dtype="|b1", shape=(None, None))
    cell_m: float = spec("cell size [m]", lo=1e-4)
    poses: dict[str, PoseData] = spec("true pose of each robot")
    scan_poses: dict[int, PoseData] = spec("true pose at each scan id")
    moves: dict[str, int] = spec("moves executed per robot")
    visited: dict[str, list[int]] = spec("coarse 0.1 m cells each robot's true path passed", default_factory=dict)
