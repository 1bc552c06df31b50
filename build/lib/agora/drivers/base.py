"""The robot's hardware interface (4.2.1): the same robot code runs over a
simulated or a real driver. A driver reports what the sensors saw and carries
out moves; it publishes its readings on the robot's sensor keys."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

from agora.robot_core.geometry import Pose
from agora.robot_core.motion import Move
from agora.schemas.robot import CameraFrame, CompassReading, FootprintScan, OdometryReading, RobotSighting


@dataclass(frozen=True)
class Readings:
    """Everything the sensors report in one iteration."""

    scan: FootprintScan | None
    """The footprint scan, when the sensor delivers one (the ideal sensor); None with a camera."""
    compass: CompassReading
    odometry: OdometryReading
    frame: CameraFrame | None = None
    """The camera frame, when the sensor is a camera: the robot classifies it into a scan (4.2.3)."""
    sightings: list[RobotSighting] = field(default_factory=list)
    """Other robots the camera shows (5.2.1)."""


class Driver(Protocol):
    async def start(self) -> tuple[Pose, int, float]:
        """Connect; return the known start pose, the environment side [cells] and the cell size [m]."""

    async def sense(self, tick: int) -> Readings:
        """Capture at the current pose."""

    async def act(self, tick: int, move: Move) -> None:
        """Carry out one move (in lockstep it takes effect at the barrier)."""


class DriverError(Exception):
    """The driver could not sense or act."""
