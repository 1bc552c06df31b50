"""What the robot's camera tells it (4.2.3, 5.2.1): frames to footprint scans, and the supervisor in view.

With the ideal sensor the driver hands over footprint scans and sightings as they are.
With camera frames the obstacle classifier turns each frame into the same footprint scan
(the cell classes are published on ``robots/{rid}/sensors/cells`` and kept for scoring),
and in COLLABORATION mode with a robot model the robot finds its supervisor in its frames
itself (:class:`~agora.agents.robot.vision.RobotFinder`).
"""

from __future__ import annotations

import dataclasses
from collections import deque
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from agora.agents.robot.vision import RobotFinder
from agora.agents.runtime import keys
from agora.drivers.base import DriverError, Readings
from agora.robot_core.geometry import Pose
from agora.robot_core.motion import MotionParams
from agora.robot_core.vision import model_file, robot_model_file
from agora.robot_core.vision.camera import CameraModel
from agora.robot_core.vision.classifier import ObstacleModel
from agora.robot_core.vision.robot_detection import RobotModels
from agora.robot_core.vision.to_scan import FrameToScan
from agora.schemas.robot import CameraFrame, FootprintScan, RobotState
from agora.schemas.vision import CellClasses

CLASSIFIED_KEPT = 5000
"""Frames whose cell classes a robot keeps in memory (camera sensor only)."""


class Publisher(Protocol):
    def publish(self, suffix: str, msg: Any) -> None: ...


def _read_file(path: str, what: str) -> bytes:
    """A model file's bytes, or a ModelFileError saying which file could not be read."""
    try:
        return Path(path).read_bytes()
    except OSError as exc:
        raise model_file.ModelFileError(f"cannot read {what} {path}: {exc.strerror}") from exc


def read_obstacle_model(path: str) -> ObstacleModel:
    return model_file.loads(_read_file(path, "obstacle model"), source=path)


def read_robot_model(path: str) -> RobotModels:
    return robot_model_file.loads(_read_file(path, "robot model"), source=path)


class Perception:
    """One robot's vision: the classifier of its frames and the detector of other robots."""

    def __init__(self, bus: Publisher, *, rid: str) -> None:
        self.bus = bus
        self.rid = rid
        self.vision: FrameToScan | None = None
        """The obstacle classifier (``RobotConfig.obstacle_model``)."""
        self.finder: RobotFinder | None = None
        """The vision detector of other robots (camera frames, COLLABORATION mode, ``robot_model``)."""
        self.classified: deque[CellClasses] = deque(maxlen=CLASSIFIED_KEPT)
        """The latest frames' cell classes, as published (for scoring outside the robot)."""

    def load(self, motion: MotionParams, *, obstacle_model: str, robot_model: str) -> None:
        """Load the model files named (empty: none); a ModelFileError says which could not be read."""
        if obstacle_model:
            self.vision = FrameToScan.create(read_obstacle_model(obstacle_model), CameraModel.from_motion(motion))
        if robot_model:
            self.finder = RobotFinder(read_robot_model(robot_model), CameraModel.from_motion(motion), motion)

    def scan(self, readings: Readings) -> FootprintScan | None:
        """The footprint scan of this iteration: the driver's, or the classified frame's; None: neither."""
        if readings.scan is not None:
            return readings.scan
        if readings.frame is None:
            return None
        return self._scan_of_frame(readings.frame)

    def _scan_of_frame(self, frame: CameraFrame) -> FootprintScan:
        """Camera frame → the same footprint scan the ideal sensor gives, through the classifier (4.2.3)."""
        if self.vision is None:
            raise DriverError(f"{self.rid}: the driver delivers camera frames but the robot has no obstacle model "
                              "(RobotConfig.obstacle_model)")
        classes, points, occupied = self.vision(frame.rgb)
        cells = CellClasses(rid=self.rid, tick=frame.tick, scan_id=frame.scan_id, classes=classes)
        self.classified.append(cells)
        scan = FootprintScan(rid=self.rid, tick=frame.tick, scan_id=frame.scan_id, points_robot_m=points,
                             occupied=occupied)
        self.bus.publish(keys.robot_sensor(self.rid, "cells"), cells)
        self.bus.publish(keys.robot_sensor(self.rid, "footprint"), scan)
        return scan

    def robots_in_view(self, readings: Readings, *, looking_for: list[RobotState], pose: Pose,
                       cov_xy_m2: np.ndarray) -> Readings:
        """With the vision detector, the sightings are what it finds of ``looking_for`` in the frame (5.2.1)."""
        if self.finder is None or readings.frame is None:
            return readings
        frame = readings.frame
        seen = self.finder.sightings(frame.rgb, pose=pose, cov_xy_m2=cov_xy_m2, looking_for=looking_for,
                                     scan_id=frame.scan_id) if looking_for else []
        return dataclasses.replace(readings, sightings=seen)
