"""Run a mission on the pre-issue-28 evaluation path, for benches that print old beside new in one process."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

from agora.robot_core._reference import clearance as old_clearance
from agora.robot_core._reference import route as old_route
from agora.robot_core._reference import select as old_select
from agora.robot_core._reference.profit import local_area_profit, wide_area_profit
from agora.robot_core.behaviours import close_loop, follow_path, local_area_exploration
from agora.robot_core.behaviours.local_area_exploration import LocalAreaExploration
from agora.robot_core.behaviours.wide_area_exploration import WideAreaExploration
from agora.robot_core.local_map import LocalMap
from agora.robot_core.planning import select


class _OldClearance:
    """ClearanceMap's interface over the old per-move check."""

    def __init__(self, local_map: LocalMap, *, radius_m: float) -> None:
        self.local_map, self.radius_m = local_map, radius_m

    def is_clear(self, start_m: tuple[float, float], end_m: tuple[float, float]) -> bool:
        return old_clearance.move_is_clear(self.local_map, start_m, end_m, radius_m=self.radius_m)


@contextlib.contextmanager
def reference_mode() -> Iterator[None]:
    """Within the block, calculate_profit and the behaviours' planning run the old code (this process only)."""
    patches = [
        (LocalAreaExploration, "calculate_profit", lambda self, request: local_area_profit(request)),
        (WideAreaExploration, "calculate_profit", lambda self, request: wide_area_profit(request)),
        (select, "planner_for", old_select.planner_for),
        (local_area_exploration, "ClearanceMap", _OldClearance),
        (follow_path, "plan_local", old_route.plan_local),
        (close_loop, "reachable_from", old_route.reachable_from),
    ]
    saved = [(owner, name, getattr(owner, name)) for owner, name, _ in patches]
    try:
        for owner, name, value in patches:
            setattr(owner, name, value)
        yield
    finally:
        for owner, name, value in saved:
            setattr(owner, name, value)
