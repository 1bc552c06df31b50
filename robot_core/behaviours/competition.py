"""The chance that this robot, not another, gets to a target first (4.2.4, 4.2.5).

Each robot assumes the nearest robot will take a target: the probability of
success is 1 if this robot is the nearest, otherwise the ratio of the nearest
other robot's distance to its own. Both explorations (local-area and
wide-area targets) rate their targets with it.
"""

from __future__ import annotations

import math

from agora.robot_core.geometry import Pose


def success_probability(target_m: tuple[float, float], pose: Pose, others_m: list[tuple[float, float]]) -> float:
    """The probability of success of a target at ``target_m`` [m] for a robot at ``pose``; others at ``others_m``."""
    own = math.hypot(target_m[0] - pose.x_m, target_m[1] - pose.y_m)
    if not others_m:
        return 1.0
    nearest = min(math.hypot(target_m[0] - x, target_m[1] - y) for x, y in others_m)
    if nearest >= own:
        return 1.0
    return nearest / max(own, 1e-9)
