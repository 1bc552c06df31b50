"""Conversions between robot_core's values and the wire's messages, in one place."""

from __future__ import annotations

from agora.robot_core.geometry import Pose
from agora.schemas.common import PoseData


def pose_data(pose: Pose) -> PoseData:
    return PoseData(x_m=pose.x_m, y_m=pose.y_m, theta_rad=pose.theta_rad)


def pose_of(data: PoseData) -> Pose:
    return Pose(data.x_m, data.y_m, data.theta_rad)
