"""Choosing a view planner by ``NavigationData.navigation_type`` (4.2.4).

A behaviour flags in its NavigationData which planner its target needs: the
simple planner (rotate, then drive straight), the accurate inverse-kinematics
planner (fig. 4.10) or greedy hill climbing (fig. 4.13). All three take the
same arguments and return a ViewPlan, or None when the target cannot be viewed.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping, Sequence
from types import MappingProxyType
from typing import Protocol

from agora.robot_core.geometry import Pose
from agora.robot_core.motion import MotionParams
from agora.robot_core.planning.accurate import AccuratePlanner, plan_view_accurate
from agora.robot_core.planning.hill_climbing import plan_view_hill_climbing
from agora.robot_core.planning.simple import ClearFn, ViewPlan, plan_view


class Planner(Protocol):
    def __call__(self, pose: Pose, target_m: tuple[float, float], motion: MotionParams, *,
                 leeway_m: float, is_clear: ClearFn) -> ViewPlan | None: ...


# Local-area targets lie within a metre: up to two rotation/forward pairs reach them
# all (the thesis's robots estimated 1.46 moves per target), at a third of the time
# that searching three pairs takes.
LOCAL_ACCURATE_LIMITS = MappingProxyType({"max_pairs": 2, "max_rotation_steps": 3, "max_moves": 6})
LOCAL_ACCURATE = functools.partial(plan_view_accurate, max_pairs=LOCAL_ACCURATE_LIMITS["max_pairs"],
                                   max_rotation_steps=LOCAL_ACCURATE_LIMITS["max_rotation_steps"],
                                   max_moves=LOCAL_ACCURATE_LIMITS["max_moves"])

PLANNERS: Mapping[str, Planner] = MappingProxyType({
    "simple": plan_view,
    "accurate": LOCAL_ACCURATE,
    "hill_climbing": plan_view_hill_climbing,
})
"""navigation_type → planner."""


def planner_for(navigation_type: str) -> Planner:
    """The planner named by ``navigation_type``; ValueError naming the known types otherwise."""
    try:
        return PLANNERS[navigation_type]
    except KeyError:
        known = ", ".join(repr(name) for name in PLANNERS)
        raise ValueError(f"unknown navigation_type {navigation_type!r}; known: {known}") from None


def plan_for(navigation_type: str, pose: Pose, target_m: tuple[float, float], motion: MotionParams, *,
             leeway_m: float, is_clear: ClearFn) -> ViewPlan | None:
    """Plan with the planner named by ``navigation_type`` (see ``planner_for``)."""
    return planner_for(navigation_type)(pose, target_m, motion, leeway_m=leeway_m, is_clear=is_clear)


class TargetPlanner(Protocol):
    """Plans from one pose to many targets (a ProfitRequest's)."""

    def screen(self, targets_m: Sequence[tuple[float, float]]) -> None: ...

    def plan(self, target_m: tuple[float, float]) -> ViewPlan | None: ...


class _OneByOne:
    """A TargetPlanner that calls the planner once per target."""

    def __init__(self, planner: Planner, pose: Pose, motion: MotionParams, *, leeway_m: float,
                 is_clear: ClearFn) -> None:
        self.planner, self.pose, self.motion, self.leeway_m, self.is_clear = planner, pose, motion, leeway_m, is_clear

    def screen(self, targets_m: Sequence[tuple[float, float]]) -> None:
        """Nothing to share between targets."""

    def plan(self, target_m: tuple[float, float]) -> ViewPlan | None:
        return self.planner(self.pose, target_m, self.motion, leeway_m=self.leeway_m, is_clear=self.is_clear)


def target_planner(navigation_type: str, pose: Pose, motion: MotionParams, *, leeway_m: float,
                   is_clear: ClearFn) -> TargetPlanner:
    """What plan_for(navigation_type, pose, target, ...) plans, for many targets from one pose: the accurate
    planner screens them all in one array pass (issue 28)."""
    if navigation_type == "accurate":
        limits = LOCAL_ACCURATE_LIMITS
        return AccuratePlanner(pose, motion, leeway_m=leeway_m, is_clear=is_clear, max_pairs=limits["max_pairs"],
                               max_rotation_steps=limits["max_rotation_steps"], max_moves=limits["max_moves"])
    return _OneByOne(planner_for(navigation_type), pose, motion, leeway_m=leeway_m, is_clear=is_clear)
