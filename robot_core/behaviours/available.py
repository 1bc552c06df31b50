"""AVAILABLE (2.2.2): the bottom of the stack; the robot waits to adopt something."""

from __future__ import annotations

from agora.robot_core.behaviours.base import Behaviour
from agora.robot_core.behaviours.names import BehaviourName


class Available(Behaviour):
    name = BehaviourName.AVAILABLE
    level = "high"
