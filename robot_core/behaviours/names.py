"""The names of the built-in behaviours (2.2.2, 4.2, 5.2) and of the planners and modes, as types.

``BehaviourName`` is a ``StrEnum``: each member *is* its string, so it travels on the
wire unchanged (``ProfitRequest.behaviour == "FOLLOW_PATH"``), compares equal to it, and
a plug-in behaviour (entry-point group ``agora.behaviours``) keeps a plain ``str`` name of
its own. ``PlannerName`` and ``MissionMode`` are the ``Literal`` types of the values the
codec validates (defined with the messages that carry them, ``schemas.compute``).
"""

from __future__ import annotations

import enum
from typing import Literal, TypeAlias

from agora.schemas.compute import NavigationType, PlannerName


class BehaviourName(enum.StrEnum):
    """The built-in behaviours."""

    AVAILABLE = "AVAILABLE"
    """The bottom of the stack: waiting to adopt something (2.2.2)."""
    LOCAL_AREA_EXPLORATION = "LOCAL_AREA_EXPLORATION"
    """Explore the 14 × 14-cell targets of the local map (4.2.4)."""
    WIDE_AREA_EXPLORATION = "WIDE_AREA_EXPLORATION"
    """Go to another local map worth exploring (4.2.5)."""
    FOLLOW_PATH = "FOLLOW_PATH"
    """Drive to a point around what the robot has seen (low level, pushed by others)."""
    AVOID_COLLISION = "AVOID_COLLISION"
    """Turn away from a robot close ahead (low level, triggered)."""
    SUPERVISION = "SUPERVISION"
    """Stand still as a landmark for a partner (5.2.2)."""
    CLOSE_LOOP = "CLOSE_LOOP"
    """Return into view of the supervisor and remove the path's error (5.2.3)."""
    RECONNAISSANCE = "RECONNAISSANCE"
    """Search for a supervisor that is not where it should be (5.2.3)."""


MissionMode: TypeAlias = Literal["independent", "collaboration"]
"""INDEPENDENT robots (chapter 4) or COLLABORATION through coalitions (chapter 5)."""
RouteKind: TypeAlias = Literal["local-maps", "terrain"]
"""How wide-area routes are found: over the wide-area grid's local maps, or over the aggregator's terrain."""

__all__ = ["BehaviourName", "MissionMode", "NavigationType", "PlannerName", "RouteKind"]
