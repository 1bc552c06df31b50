"""Behaviours and the default registry (2.2.2)."""

from __future__ import annotations

from agora.robot_core.behaviours.available import Available
from agora.robot_core.behaviours.avoid_collision import AvoidCollision
from agora.robot_core.behaviours.base import BehaviourRegistry
from agora.robot_core.behaviours.close_loop import CloseLoop
from agora.robot_core.behaviours.follow_path import FollowPath
from agora.robot_core.behaviours.local_area_exploration import LocalAreaExploration
from agora.robot_core.behaviours.reconnaissance import Reconnaissance
from agora.robot_core.behaviours.supervision import Supervision
from agora.robot_core.behaviours.wide_area_exploration import WideAreaExploration

BUILT_IN = (Available, LocalAreaExploration, WideAreaExploration, FollowPath, AvoidCollision, Supervision, CloseLoop,
            Reconnaissance)


def default_registry(*, discover: bool = True) -> BehaviourRegistry:
    """The built-in behaviours, plus any advertised under the ``agora.behaviours`` entry points."""
    registry = BehaviourRegistry()
    for cls in BUILT_IN:
        registry.register(cls)
    if discover:
        registry.discover()
    return registry
