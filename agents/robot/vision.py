"""Robots seeing robots in their camera frames (thesis 5.2.1, fig. 5.2), for the robot actor.

With ``--sensor camera`` in COLLABORATION mode the world hands out no
sightings: an explorer runs its own frames through the vision detector
(:func:`robot_core.vision.robot_detection.detect_robot`) for the robot that
matters, its supervisor. Its reported pose and the explorer's own estimate say
whether the supervisor can be in view at all; frames where it cannot are not
searched (keeping the ticks/s). The supervisor's reported heading minus the
explorer's own is the detector's heading hint, "the initial slope estimate
used to cut down the search space". A detection becomes a
:class:`~schemas.robot.RobotSighting` carrying the detector's covariance.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from agora.robot_core.geometry import Pose, wrap_angle
from agora.robot_core.loop_closing import relative_pose
from agora.robot_core.motion import MotionParams
from agora.robot_core.vision.camera import CameraModel
from agora.robot_core.vision.robot_detection import RobotModels, detect_robot
from agora.schemas.robot import RobotSighting, RobotState

DETECTIONS_KEPT = 5000
"""Detections a robot keeps in memory."""
SIGMA_MARGIN = 3.0
"""The supervisor counts as possibly in view when it is within this many σ of the estimates' error of the view."""


@dataclass
class RobotFinder:
    """One robot's vision detector: which frames to search, and the sightings found in them."""

    models: RobotModels
    camera: CameraModel
    motion: MotionParams
    searched: int = 0
    """Frames run through the detector."""
    skipped: int = 0
    """Frames not searched: the robot looked for could not be in view by the estimates."""
    found: dict[str, int] = field(default_factory=dict)
    """Detections per robot seen."""
    detections: deque[tuple[int, RobotSighting]] = field(default_factory=lambda: deque(maxlen=DETECTIONS_KEPT))
    """The latest detections with the scan id of their frame (for scoring outside the robot)."""
    looked: deque[tuple[int, str]] = field(default_factory=lambda: deque(maxlen=DETECTIONS_KEPT))
    """The latest (scan id, robot) the detector looked for, found or not."""

    def may_show(self, relative: Pose, margin_m: float) -> bool:
        """Could a robot at ``relative`` (observer frame, estimated, ± ``margin_m``) be in the frame?"""
        radius = self.motion.body_radius_m
        distance = math.hypot(relative.x_m, relative.y_m)
        if relative.x_m <= -radius - margin_m:
            return False
        near_m, far_m = self.motion.camera_near_m, self.motion.camera_far_m
        if not near_m - radius - margin_m <= distance <= far_m + radius + margin_m:
            return False
        bearing = abs(math.atan2(relative.y_m, relative.x_m))
        return bearing <= 0.5 * self.motion.camera_fov_rad + math.atan2(radius + margin_m, max(distance, 1e-6))

    def sightings(self, rgb: np.ndarray, *, pose: Pose, cov_xy_m2: np.ndarray,
                  looking_for: list[RobotState], scan_id: int = -1) -> list[RobotSighting]:
        """The robots of ``looking_for`` (their reported states) the frame shows, in robot-id order.

        pose, cov_xy_m2: the observer's own estimate (world frame); scan_id: the frame's.
        """
        candidates = []
        for state in sorted(looking_for, key=lambda s: s.rid):
            other = Pose(state.pose.x_m, state.pose.y_m, state.pose.theta_rad)
            relative = relative_pose(pose, other)
            spread = float(np.trace(np.asarray(cov_xy_m2)) + np.trace(np.asarray(state.cov_xy_m2)))
            if self.may_show(relative, SIGMA_MARGIN * math.sqrt(max(spread, 0.0))):
                candidates.append((state.rid, relative))
        if not candidates:
            self.skipped += 1
            return []
        self.searched += 1
        seen = []
        for rid, relative in candidates:
            self.looked.append((scan_id, rid))
            observation = detect_robot(rgb, camera=self.camera, models=self.models, rid=rid,
                                       observed_heading_hint_rad=relative.theta_rad)
            if observation is None:
                continue
            self.found[rid] = self.found.get(rid, 0) + 1
            q = observation.pose_robot
            seen.append(RobotSighting(rid=rid, x_m=q.x_m, y_m=q.y_m, theta_rad=wrap_angle(q.theta_rad),
                                      cov_xy_m2=np.array(observation.cov[:2, :2], dtype=np.float64)))
            self.detections.append((scan_id, seen[-1]))
        return seen
