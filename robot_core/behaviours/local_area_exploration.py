"""LOCAL_AREA_EXPLORATION (4.2.4): explore the 14×14-cell targets of the local map.

calculate_profit looks at every target of the robot's local map that is not yet
explored (mapped fraction below the threshold, 0.9), plans the moves that bring
the camera's view centre onto it, and rates it:

- gross: the Map Aggregator's revenue km·m·(1 − e′/emax) for the m cells
  still unmapped in the camera footprint from the pose the plan ends at, at the
  error e′ expected on arrival;
- probability of success: 1 if this robot is the nearest to the target,
  otherwise the ratio of the nearest other robot's distance to its own (each
  robot assumes the nearest robot will take the target);
- expenditure: the share ks of the gross owed to the wide-area target whose
  area (its local map) holds the target's centre, while that exploration
  session is open (4.2.5); targets outside the area owe nothing;
- resources: ke·(e′ − e) + kb·(battery used) + kt·(iterations).

The target with the best utility wins. The function is pure over its
ProfitRequest, so a worker computes exactly what the robot would.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from agora.robot_core.behaviours.base import (
    CONTINUE,
    Behaviour,
    BehaviourState,
    Check,
    MemoryKey,
    Outcome,
    RobotContext,
    StackEntry,
    StackOp,
)
from agora.robot_core.behaviours.competition import success_probability
from agora.robot_core.behaviours.names import BehaviourName
from agora.robot_core.behaviours.wide_area_exploration import SESSION_KEY
from agora.robot_core.cells import is_mapped
from agora.robot_core.estimation import move_covariance
from agora.robot_core.economy import map_revenue, profit_data, utility
from agora.robot_core.geometry import Pose, error_magnitude_cells2, in_square, propagate_covariance
from agora.robot_core.local_map import LocalMap, MapGeometry
from agora.robot_core.motion import MotionParams, Move, params_from_text
from agora.robot_core.planning.clearance import ClearanceMap
from agora.robot_core.planning.hill_climbing import escape_move
from agora.robot_core.planning.select import plan_for, target_planner
from agora.robot_core.planning.simple import view_centre, view_distance_m
from agora.robot_core.view import ViewCounter, footprint_rays
from agora.schemas.compute import Economy, NavigationData, ProfitReply, ProfitRequest
from agora.robot_core.wire import pose_data, pose_of

LEEWAY_M = 0.15
"""How close the view centre must come to a target's centre, by default
(``ProfitRequest.view_leeway_m`` sets it per mission)."""
MIN_NEW_CELLS = 10
"""Targets where one view would map fewer new cells are not worth a move."""
MAX_ITERATIONS = 12
"""Give up a target after this many iterations."""
FAILED_MEMORY_TICKS = 60
"""A target the robot failed to explore is not offered again for this many iterations."""
MEMORY_KEY: MemoryKey[dict[tuple[int, int, int, int], int]] = MemoryKey("local_area_exploration.failed")
"""Targets (i, j, ti, tj) this behaviour failed to explore, with the tick: not offered for FAILED_MEMORY_TICKS."""
TARGET_LOG_KEY: MemoryKey[list[dict[str, Any]]] = MemoryKey("local_area_exploration.targets")
"""One record per target adopted (the planner report, table 4.4, and the wide-area statistics)."""


@dataclass
class LocalAreaState(BehaviourState):
    """One target's exploration."""

    fraction_at_adoption: float = 0.0
    """The target's mapped fraction when adopted."""
    local_map_mapped: float = 0.0
    """The local map's mapped fraction when adopted."""
    cells_at_adoption: int = 0
    """Cells of the local map mapped when adopted."""
    estimated_moves: int = 0
    """The moves the plan took (the reply's ``planned_moves``)."""
    expected_cells: float = 0.0
    """The new cells the view was expected to map."""
    moves: int = 0
    """Moves made so far."""
    viewed: bool = False
    """The planned view was taken (or no plan does better from here)."""


def predicted_covariance(cov: np.ndarray, pose: Pose, moves: tuple[Move, ...], poses: tuple[Pose, ...],
                         motion: MotionParams) -> np.ndarray:
    """Covariance after a sequence of planned moves (eq. 2.5), heading from the compass."""
    headings = [pose.theta_rad] + [p.theta_rad for p in poses[:-1]]
    for move, heading in zip(moves, headings, strict=True):
        distance_m, move_cov = _move_terms(motion, move)
        cov = propagate_covariance(cov, distance_m=distance_m, heading_rad=heading, move_cov=move_cov)
    return cov


_MOVE_TERMS: dict[tuple[int, Move], tuple[MotionParams, float, np.ndarray]] = {}


def _move_terms(motion: MotionParams, move: Move) -> tuple[float, np.ndarray]:
    """(|forward distance|, [d, θ] covariance) of a move, memoised per platform (the same for every pose)."""
    key = (id(motion), move)
    entry = _MOVE_TERMS.get(key)
    if entry is None or entry[0] is not motion:
        if len(_MOVE_TERMS) >= 4096:
            _MOVE_TERMS.clear()
        cov = move_covariance(motion, move)
        cov.setflags(write=False)
        entry = _MOVE_TERMS[key] = (motion, abs(motion.calibration(move).delta_fwd_m), cov)
    return entry[1], entry[2]


def battery_fraction(moves: tuple[Move, ...], motion: MotionParams, *, idle_steps: int) -> float:
    """Fraction of a full battery the moves and idle iterations use."""
    energy = sum(motion.battery_rotation_j if m.kind == "rotate" else motion.battery_forward_j for m in moves)
    energy += idle_steps * motion.battery_idle_j
    return energy / motion.battery_capacity_j


def owed_share(request: ProfitRequest, target_m: tuple[float, float]) -> float:
    """The share of a target's revenue owed to the wide-area target whose area holds it (4.2.5)."""
    if request.share_area is None or in_square(target_m, request.share_area):
        return request.revenue_share
    return 0.0


def utility_bound(pose: Pose, target_m: tuple[float, float], motion: MotionParams, economy: Economy, *,
                  e0: float, share: float, view_cells: float, leeway_m: float) -> float:
    """An upper bound of a target's utility, from its distance alone (for branch and bound).

    No view maps more than the whole footprint, error only grows, and reaching a
    view of a target at distance d takes at least one move and at least
    (d − view distance − leeway) / longest burst forward moves.
    """
    distance = math.hypot(target_m[0] - pose.x_m, target_m[1] - pose.y_m)
    reach = motion.forward_calibration(motion.max_burst_us).delta_fwd_m
    forwards = max(0, math.ceil((distance - view_distance_m(motion) - leeway_m) / reach))
    moves = max(1, forwards)
    gross = map_revenue(view_cells, e0, km=economy.km, emax=economy.emax) * (1.0 - share)
    energy = forwards * motion.battery_forward_j + (moves + 1) * motion.battery_idle_j
    if forwards == 0:
        energy += min(motion.battery_forward_j, motion.battery_rotation_j)
    resources = economy.kt * (moves + 1) + economy.kb * energy / motion.battery_capacity_j
    return gross / max(resources, 1e-6)


class _Evaluation:
    """What calculate_profit shares between the targets of one request: the map, the clearance map dilated
    once, the view counter and the planner that screens every target in one pass (issue 28)."""

    def __init__(self, request: ProfitRequest) -> None:
        self.request = request
        self.geometry = geometry = MapGeometry(*request.geometry)
        self.motion = motion = params_from_text(request.robot_toml)
        self.pose = pose_of(request.pose)
        self.local = LocalMap.from_base(geometry, (request.local_index[0], request.local_index[1]),
                                        request.local_cells)
        self.e0 = error_magnitude_cells2(request.cov_xy_m2, cell_m=geometry.cell_m)
        rays = footprint_rays(motion.camera_near_m, motion.camera_far_m, motion.camera_fov_rad, geometry.cell_m)
        self.view_cells_max = float(rays[1].sum())
        self.views = ViewCounter(self.local, rays)
        is_clear = ClearanceMap(self.local, radius_m=motion.body_radius_m).is_clear  # move_is_clear, dilated once
        self.planner = target_planner(request.estimate_planner, self.pose, motion, leeway_m=request.view_leeway_m,
                                      is_clear=is_clear)
        self.others_m = list(request.others_m)
        self._covariances: dict[tuple[Move, ...], np.ndarray] = {}

    def candidates(self) -> list[tuple[float, int, int, tuple[float, float], float]]:
        """(−utility bound, tj, ti, centre [m], owed share) of every target worth evaluating, best bound first."""
        request, geometry, local = self.request, self.geometry, self.local
        stats = local.target_stats()
        n, t = geometry.targets_per_axis, geometry.target_cells
        unmapped = (~is_mapped(local.grid)).reshape(n, t, n, t).sum(axis=(1, 3))
        excluded = {tuple(t) for t in request.excluded_targets}
        candidates = []
        for tj in range(n):
            for ti in range(n):
                if stats[tj, ti] >= request.explored_threshold:
                    continue
                if unmapped[tj, ti] < MIN_NEW_CELLS or (*local.index, ti, tj) in excluded:
                    continue
                target_m = geometry.target_centre_m(local.index, (ti, tj))
                if request.region is not None and not in_square(target_m, request.region):
                    continue  # an explorer in a coalition explores its supervision area (5.2.2)
                share = owed_share(request, target_m)
                bound = utility_bound(self.pose, target_m, self.motion, request.economy, e0=self.e0, share=share,
                                      leeway_m=request.view_leeway_m, view_cells=self.view_cells_max)
                candidates.append((-bound, tj, ti, target_m, share))
        candidates.sort()
        return candidates

    def covariance(self, moves: tuple[Move, ...], poses: tuple[Pose, ...]) -> np.ndarray:
        """predicted_covariance(request.cov_xy_m2, pose, moves, poses, motion), each plan prefix computed once
        per request (the plans of a request share their first moves; the operations are the same, in order)."""
        cov: np.ndarray = np.asarray(self.request.cov_xy_m2)
        headings = [self.pose.theta_rad] + [p.theta_rad for p in poses[:-1]]
        for i in range(len(moves)):
            key = moves[:i + 1]
            known = self._covariances.get(key)
            if known is None:
                distance_m, move_cov = _move_terms(self.motion, moves[i])
                known = self._covariances[key] = propagate_covariance(cov, distance_m=distance_m,
                                                                      heading_rad=headings[i], move_cov=move_cov)
            cov = known
        return cov

    def rate(self, target_m: tuple[float, float], share: float, target: tuple[int, int],
             behaviour: str) -> tuple[float, ProfitReply] | None:
        """(utility, reply) of viewing one target; None if it cannot be viewed or is not worth it."""
        request, motion, economy, pose = self.request, self.motion, self.request.economy, self.pose
        plan = self.planner.plan(target_m)
        if plan is None or not plan.moves:
            # No plan, or the view from here: that was captured at the start of this iteration.
            return None
        final = plan.final_pose or pose
        new_cells = float(self.views.unmapped(final))
        if new_cells < MIN_NEW_CELLS:
            return None
        cov = self.covariance(plan.moves, plan.poses)
        e1 = error_magnitude_cells2(cov, cell_m=self.geometry.cell_m)
        if e1 > economy.emax:
            return None
        ticks = len(plan.moves) + 1
        gross = map_revenue(new_cells, e1, km=economy.km, emax=economy.emax)
        profit = profit_data(
            gross=gross, expenditure=share * gross,
            probability=success_probability(target_m, pose, self.others_m),
            delta_error_cells2=e1 - self.e0,
            delta_battery=battery_fraction(plan.moves, motion, idle_steps=ticks),
            ticks=ticks, economy=economy)
        value = utility(profit)
        navigation = NavigationData(destination=pose_data(final), target_point=target_m,
                                    navigation_type=request.planner, leeway_m=request.view_leeway_m)
        return value, ProfitReply(behaviour=behaviour, utility=value, profit=profit, navigation=navigation,
                                  target=target, extra={"planned_moves": float(len(plan.moves)),
                                                        "expected_error_cells2": e1, "expected_cells": new_cells})


class LocalAreaExploration(Behaviour):
    name = BehaviourName.LOCAL_AREA_EXPLORATION
    level = "high"
    profit_centric = True
    State = LocalAreaState

    def calculate_profit(self, request: ProfitRequest) -> ProfitReply:
        job = _Evaluation(request)
        candidates = job.candidates()
        # Branch and bound: best bound first; stop once no remaining target could beat the best.
        job.planner.screen([target_m for _, _, _, target_m, _ in candidates])
        best: tuple[float, ProfitReply] | None = None
        evaluated = 0
        for negative_bound, tj, ti, target_m, share in candidates:
            if best is not None and -negative_bound <= best[0]:
                break
            evaluated += 1
            rated = job.rate(target_m, share, (ti, tj), self.name)
            if rated is not None and (best is None or rated[0] > best[0]):
                best = rated
        if best is None or best[0] <= 0.0:
            return ProfitReply(behaviour=self.name, utility=0.0, evaluated=evaluated)
        return dataclasses.replace(best[1], evaluated=evaluated)

    # ------------------------------------------------------------ execution

    def _target_fraction(self, ctx: RobotContext, entry: StackEntry) -> float:
        """Mapped fraction of the target."""
        geometry = ctx.local_map.geometry
        assert entry.target is not None and entry.local_index is not None
        ix0, iy0 = geometry.target_origin_cells(entry.local_index, entry.target)
        mx0, my0 = geometry.origin_cells(ctx.local_map.index)
        t = geometry.target_cells
        lx, ly = ix0 - mx0, iy0 - my0
        side = geometry.local_cells
        if lx < 0 or ly < 0 or lx + t > side or ly + t > side:
            return 0.0  # the target left the local map: judged by the view test below
        return float(is_mapped(ctx.local_map.grid[ly:ly + t, lx:lx + t]).mean())

    def adopt(self, ctx: RobotContext, reply: ProfitReply | None) -> StackEntry:
        entry = super().adopt(ctx, reply)
        state = entry.state_as(LocalAreaState)
        if entry.target is not None:
            state.fraction_at_adoption = self._target_fraction(ctx, entry)
        state.local_map_mapped = float(is_mapped(ctx.local_map.grid).mean())
        state.cells_at_adoption = int(np.count_nonzero(is_mapped(ctx.local_map.grid)))
        state.estimated_moves = int(reply.extra.get("planned_moves", 0)) if reply else 0
        state.expected_cells = float(reply.extra.get("expected_cells", 0.0)) if reply else 0.0
        return entry

    @staticmethod
    def _cells_gained(ctx: RobotContext, entry: StackEntry) -> int | None:
        """Cells mapped in the local map since adoption; None once the robot is in another local map."""
        if tuple(ctx.local_map.index) != tuple(entry.local_index or ()):
            return None
        return int(np.count_nonzero(is_mapped(ctx.local_map.grid))) - entry.state_as(LocalAreaState).cells_at_adoption

    def _log_target(self, ctx: RobotContext, entry: StackEntry, outcome: str) -> None:
        """One record per target for the planner report and the wide-area statistics (4.2.4, 4.2.5)."""
        gained = self._cells_gained(ctx, entry)
        state = entry.state_as(LocalAreaState)
        TARGET_LOG_KEY.setdefault(ctx.memory, []).append({
            "tick": ctx.tick, "outcome": outcome, "planner": entry.navigation.navigation_type,
            "estimated_moves": state.estimated_moves, "actual_moves": state.moves,
            "local_map_mapped": state.local_map_mapped, "cells_gained": gained,
            "expected_cells": state.expected_cells})

    def handle_success(self, ctx: RobotContext, entry: StackEntry) -> StackOp:
        self._log_target(ctx, entry, "success")
        return StackOp.POP

    def check_state(self, ctx: RobotContext, entry: StackEntry) -> Check:
        if entry.target is None or entry.navigation.target_point is None:
            return Check(Outcome.FAILURE, "no target")
        fraction = self._target_fraction(ctx, entry)
        if fraction >= ctx.explored_threshold:
            return Check(Outcome.SUCCESS, f"target mapped {fraction:.2f}")
        state = entry.state_as(LocalAreaState)
        if state.viewed:
            # One view from the planned pose is what was paid for: done if it mapped anything. A view
            # that mapped nothing fails, so the target is not offered again at once: a wall nearer than
            # the camera's near range hides the whole footprint and never shows up in the map, and a
            # success here would send the robot back to the same view.
            gained = self._cells_gained(ctx, entry)
            if fraction > state.fraction_at_adoption or (gained or 0) > 0:
                return Check(Outcome.SUCCESS, f"viewed, target mapped {fraction:.2f}")
            return Check(Outcome.FAILURE, "viewed but nothing new was mapped")
        if ctx.tick - entry.adopted_tick > MAX_ITERATIONS:
            return Check(Outcome.FAILURE, "too many iterations")
        return CONTINUE

    def next_move(self, ctx: RobotContext, entry: StackEntry) -> Move | None:
        target_m = entry.navigation.target_point
        assert target_m is not None

        is_clear = ClearanceMap(ctx.local_map, radius_m=ctx.motion.body_radius_m).is_clear
        state = entry.state_as(LocalAreaState)
        leeway_m = entry.navigation.leeway_m
        plan = plan_for(entry.navigation.navigation_type, ctx.pose, target_m, ctx.motion, leeway_m=leeway_m,
                        is_clear=is_clear)
        if plan is None:
            if entry.navigation.navigation_type == "hill_climbing":
                # A greedy climber that is stuck backs away and comes round again.
                state.moves += 1
                return escape_move(ctx.pose, ctx.motion, is_clear=is_clear)
            state.viewed = True  # cannot do better from here; judge what was seen
            return None
        if not plan.moves:
            cx, cy = view_centre(ctx.pose, ctx.motion)
            state.viewed = math.hypot(cx - target_m[0], cy - target_m[1]) <= leeway_m
            return None
        state.moves += 1
        return plan.moves[0]

    def profit_request(self, ctx: RobotContext) -> ProfitRequest:
        failed = MEMORY_KEY.setdefault(ctx.memory, {})
        for key in [k for k, tick in failed.items() if ctx.tick - tick > FAILED_MEMORY_TICKS]:
            del failed[key]
        session = SESSION_KEY.get(ctx.memory, None)
        if session is not None and session.open:
            share, area = float(session.ks), session.area
        else:
            share, area = 0.0, None
        return dataclasses.replace(ctx.profit_request(self.name), excluded_targets=sorted(failed),
                                   revenue_share=share, share_area=area)

    def handle_failure(self, ctx: RobotContext, entry: StackEntry) -> StackOp:
        self._log_target(ctx, entry, "failure")
        if entry.target is not None and entry.local_index is not None:
            index, target = entry.local_index, entry.target
            MEMORY_KEY.setdefault(ctx.memory, {})[(index[0], index[1], target[0], target[1])] = ctx.tick
        return StackOp.POP
