"""Helpers for the robot's component tests: a scripted service and a local map with data to sell.

The scripted service answers the robot's parts as the aggregator or arbiter would, from a
script per key, through the same ``ask`` signature as the bus; it records what was asked.
The whole-robot behaviour over a real Zenoh router is tested by the missions (tests/sim,
tests/deploy); these tests pin each part's own rules.
"""

from __future__ import annotations

from collections import defaultdict, deque
from collections.abc import Callable
from typing import Any, TypeVar

import numpy as np

from agora.agents.runtime.bus import NoResponder
from agora.robot_core.geometry import Pose
from agora.robot_core.local_map import LocalMap, MapGeometry, SensorReading

T = TypeVar("T")
GEOMETRY = MapGeometry(env_cells=504)


class ScriptedService:
    """Answers each key from its script in turn (a reply, an exception to raise, or a function of the
    request); a key with nothing (left) in its script has no responder."""

    name = "scripted"

    def __init__(self) -> None:
        self.script: dict[str, deque[Any]] = defaultdict(deque)
        self.asked: list[tuple[str, Any]] = []

    def answer(self, key: str, *outcomes: Any) -> None:
        self.script[key].extend(outcomes)

    async def ask(self, suffix: str, msg: Any | None = None, *, expected: type[T], timeout_s: float = 2.0) -> T:
        self.asked.append((suffix, msg))
        if not self.script[suffix]:
            raise NoResponder(f"{suffix}: no responder")
        outcome = self.script[suffix].popleft()
        if isinstance(outcome, BaseException):
            raise outcome
        reply = outcome(msg) if isinstance(outcome, Callable) else outcome  # type: ignore[arg-type]
        assert isinstance(reply, expected), f"the script answers {suffix} with a {type(reply).__name__}"
        return reply

    def keys_asked(self) -> list[str]:
        return [key for key, _ in self.asked]


def sensed_local_map(index: tuple[int, int] = (5, 5), *, error_cells2: float = 1.0, scan_id: int = 1) -> LocalMap:
    """A local map holding one scan of free ground in front of a robot at its centre."""
    local = LocalMap.empty(GEOMETRY, index)
    ox, oy = GEOMETRY.origin_cells(index)
    centre = ((ox + GEOMETRY.local_cells / 2) * GEOMETRY.cell_m, (oy + GEOMETRY.local_cells / 2) * GEOMETRY.cell_m)
    points = np.array([[0.2 + 0.02 * k, 0.0] for k in range(10)], dtype=np.float32)
    local.integrate(SensorReading(scan_id=scan_id, pose=Pose(centre[0], centre[1], 0.0), error_cells2=error_cells2,
                                  points_robot_m=points, occupied=np.zeros(len(points), dtype=bool)),
                    error_scale=40.0)
    return local
