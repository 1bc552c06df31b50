"""Behaviours and the default registry (2.2.2)."""

from __future__ import annotations

from robot_core.behaviours.available import Available
from robot_core.behaviours.avoid_collision import AvoidCollision
from robot_core.behaviours.base import BehaviourRegistry
from robot_core.behaviours.close_loop import CloseLoop
from robot_core.behaviours.follow_path import FollowPath
from robot_core.behaviours.local_area_exploration import LocalAreaExploration
from robot_core.behaviours.reconnaissance import Reconnaissance
from robot_core.behaviours.supervision import Supervision
from robot_core.behaviours.wide_area_exploration import WideAreaExploration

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
