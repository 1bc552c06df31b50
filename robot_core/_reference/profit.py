"""The two profit-centric calculate_profit bodies before issue 28, verbatim (see the package docstring)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from agora.robot_core._reference.clearance import move_is_clear
from agora.robot_core._reference.route import coarse_route
from agora.robot_core._reference.select import plan_for
from agora.robot_core.behaviours.local_area_exploration import (
    MIN_NEW_CELLS,
    owed_share,
    battery_fraction,
    success_probability,
    utility_bound,
)
from agora.robot_core.behaviours.wide_area_exploration import (
    MAX_ESTIMATE_STEPS,
    MIN_DISTANCE_MAPS,
    ROTATIONS_PER_FORWARD,
    AreaEstimate,
    _traversable,
    area_of,
    centre_of,
    ring,
    search_radii,
    straight_move_increment,
)
from agora.robot_core.cells import is_mapped
from agora.robot_core.economy import map_revenue, profit_data, utility
from agora.robot_core.exploration_stats import parse_exploration_stats
from agora.robot_core.geometry import Pose, error_magnitude_cells2, in_square, propagate_covariance
from agora.robot_core.local_map import LocalMap, MapGeometry
from agora.robot_core.motion import MotionParams, Move, params_from_text
from agora.robot_core.estimation import move_covariance
from agora.robot_core.planning.terrain import (
    TERRAIN_CELLS,
    distances_from,
    frontier,
    nearest_to,
    terrain_cell,
    terrain_centre,
    waypoints_to,
)
from agora.robot_core._reference.view import footprint_rays, unmapped_in_view
from agora.robot_core.wire import pose_data, pose_of
from agora.schemas.compute import NavigationData, ProfitReply, ProfitRequest

LAE = "LOCAL_AREA_EXPLORATION"
WAE = "WIDE_AREA_EXPLORATION"


def predicted_covariance(cov: np.ndarray, pose: Pose, moves: tuple[Move, ...], poses: tuple[Pose, ...],
                         motion: MotionParams) -> np.ndarray:
    """Covariance after a sequence of planned moves (eq. 2.5), heading from the compass."""
    headings = [pose.theta_rad] + [p.theta_rad for p in poses[:-1]]
    for move, heading in zip(moves, headings):
        cov = propagate_covariance(cov, distance_m=abs(motion.calibration(move).delta_fwd_m),
                                   heading_rad=heading, move_cov=move_covariance(motion, move))
    return cov


def local_area_profit(request: ProfitRequest) -> ProfitReply:
    geometry = MapGeometry(*request.geometry)
    motion = params_from_text(request.robot_toml)
    economy = request.economy
    pose = pose_of(request.pose)
    local = LocalMap.from_base(geometry, tuple(request.local_index), request.local_cells)
    e0 = error_magnitude_cells2(request.cov_xy_m2, cell_m=geometry.cell_m)
    view_rays = footprint_rays(motion.camera_near_m, motion.camera_far_m, motion.camera_fov_rad,
                               geometry.cell_m)
    stats = local.target_stats()
    n, t = geometry.targets_per_axis, geometry.target_cells
    unmapped = (~is_mapped(local.grid)).reshape(n, t, n, t).sum(axis=(1, 3))

    def is_clear(start: tuple[float, float], end: tuple[float, float]) -> bool:
        return move_is_clear(local, start, end, radius_m=motion.body_radius_m)

    excluded = {tuple(t) for t in request.excluded_targets}
    view_cells_max = float(view_rays[1].sum())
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
            bound = utility_bound(pose, target_m, motion, economy, e0=e0, share=share,
                                  leeway_m=request.view_leeway_m,
                                  view_cells=view_cells_max)
            candidates.append((-bound, tj, ti, target_m, share))
    # Branch and bound: best bound first; stop once no remaining target could beat the best.
    candidates.sort()
    best: tuple[float, ProfitReply] | None = None
    evaluated = 0
    for negative_bound, tj, ti, target_m, share in candidates:
        if best is not None and -negative_bound <= best[0]:
            break
        evaluated += 1
        plan = plan_for(request.estimate_planner, pose, target_m, motion, leeway_m=request.view_leeway_m,
                        is_clear=is_clear)
        if plan is None or not plan.moves:
            # No plan, or the view from here: that was captured at the start of this iteration.
            continue
        new_cells = float(unmapped_in_view(local, plan.final_pose or pose, view_rays))
        if new_cells < MIN_NEW_CELLS:
            continue
        cov = predicted_covariance(request.cov_xy_m2, pose, plan.moves, plan.poses, motion)
        e1 = error_magnitude_cells2(cov, cell_m=geometry.cell_m)
        if e1 > economy.emax:
            continue
        ticks = len(plan.moves) + 1
        gross = map_revenue(new_cells, e1, km=economy.km, emax=economy.emax)
        profit = profit_data(
            gross=gross, expenditure=share * gross,
            probability=success_probability(target_m, pose, list(request.others_m)),
            delta_error_cells2=e1 - e0,
            delta_battery=battery_fraction(plan.moves, motion, idle_steps=ticks),
            ticks=ticks, economy=economy)
        value = utility(profit)
        if best is not None and value <= best[0]:
            continue
        final = plan.final_pose or pose
        navigation = NavigationData(
            destination=pose_data(final),
            target_point=target_m, navigation_type=request.planner, leeway_m=request.view_leeway_m)
        best = (value, ProfitReply(behaviour=LAE, utility=value, profit=profit,
                                   navigation=navigation, target=(ti, tj),
                                   extra={"planned_moves": float(len(plan.moves)),
                                          "expected_error_cells2": e1, "expected_cells": new_cells}))
    if best is None or best[0] <= 0.0:
        return ProfitReply(behaviour=LAE, utility=0.0, evaluated=evaluated)
    reply = best[1]
    return ProfitReply(behaviour=reply.behaviour, utility=reply.utility, profit=reply.profit,
                       navigation=reply.navigation, target=reply.target, evaluated=evaluated,
                       extra=reply.extra)


class Routes:
    """The way to each candidate area: over known terrain when the request carries the aggregator's terrain cells
    (``robot_core.planning.terrain``), else over local maps (A* over the traversable ones)."""

    def __init__(self, request: ProfitRequest, traversable: np.ndarray) -> None:
        self.geometry = MapGeometry(*request.geometry)
        self.pose = pose_of(request.pose)
        self.here = tuple(request.local_index)
        self.traversable = traversable
        self.terrain = request.wide_terrain
        cell_m = self.geometry.cell_m
        if self.terrain is not None:
            self.side_m = TERRAIN_CELLS * cell_m
            start = terrain_cell(self.pose.x_m, self.pose.y_m, cell_m=cell_m, shape=self.terrain.shape)
            self.distance = distances_from(self.terrain, start)
            # Where there is unseen ground to drive up to; without the layer, any reached ground.
            self.goals = (self.distance >= 0 if request.wide_unseen is None
                          else frontier(self.distance, request.wide_unseen))
            rows, cols = np.mgrid[0:self.terrain.shape[0], 0:self.terrain.shape[1]]
            self._centres = ((cols + 0.5) * self.side_m, (rows + 0.5) * self.side_m)

    def to(self, index: tuple[int, int]) -> tuple[tuple[float, float], float] | None:
        """(goal [m], trip length [m]) to local map ``index``, or None if no route is known.

        Over terrain, the goal is the reached terrain cell next to unseen ground in the map's area nearest its
        centre; None if the area has none (its unknown ground lies beyond walls, say). The trip runs on from the
        goal to the map's centre, as over local maps: priced only up to a goal on the area's near edge, every
        area beside known ground would be a few moves' trip for a whole area's revenue.
        """
        centre = centre_of(self.geometry, index)
        if self.terrain is None:
            passable = self.traversable.copy()
            passable[index[1], index[0]] = True
            route = coarse_route(passable, self.here, index)
            if route is None:
                return None
            straight = math.hypot(centre[0] - self.pose.x_m, centre[1] - self.pose.y_m)
            return centre, max(straight, (len(route) - 1) * self.geometry.step_cells * self.geometry.cell_m)
        area = area_of(self.geometry, index)
        half = area[2] / 2
        xs, ys = self._centres
        inside = (np.abs(xs - area[0]) < half) & (np.abs(ys - area[1]) < half)
        cell = nearest_to(self.distance, inside & self.goals, (centre[0] / self.side_m, centre[1] / self.side_m))
        if cell is None:
            return None
        goal = terrain_centre(cell, cell_m=self.geometry.cell_m)
        straight = math.hypot(centre[0] - self.pose.x_m, centre[1] - self.pose.y_m)
        on = math.hypot(centre[0] - goal[0], centre[1] - goal[1])
        return goal, max(straight, float(self.distance[cell[1], cell[0]]) * self.side_m + on)

    def waypoints(self, goal: tuple[float, float]) -> list[tuple[float, float]]:
        """The way to a goal ``to`` gave, over terrain ([] over local maps: FOLLOW_PATH drives straight for it)."""
        if self.terrain is None:
            return []
        cell = terrain_cell(*goal, cell_m=self.geometry.cell_m, shape=self.terrain.shape)
        return waypoints_to(self.distance, cell, cell_m=self.geometry.cell_m)


def estimate_area(*, mapped_fraction: float, cov: np.ndarray, heading_rad: float,
                  request: ProfitRequest) -> AreaEstimate:
    """Fig. 4.16: iterate local-area targets until the area counts as explored, or the error passes emax."""
    stats = parse_exploration_stats(request.robot_toml)
    motion = params_from_text(request.robot_toml)
    geometry = MapGeometry(*request.geometry)
    economy = request.economy
    # Straight moves of one kind add the same J C Jᵀ each (eq. 2.5), so k moves add k times it.
    step = straight_move_increment(motion, heading_rad)
    total, targets, moves_total, p = 0.0, 0, 0.0, mapped_fraction
    e = error_magnitude_cells2(cov, cell_m=geometry.cell_m)
    cells_per_map = geometry.local_cells * geometry.local_cells
    while p < stats.explored_threshold and targets < MAX_ESTIMATE_STEPS:
        cells, moves = stats.per_target(p)
        cov = cov + round(moves) * step
        e = error_magnitude_cells2(cov, cell_m=geometry.cell_m)
        if e > economy.emax or cells <= 0.0:
            break
        total += map_revenue(cells, e, km=economy.km, emax=economy.emax)
        moves_total += moves
        p += cells / cells_per_map
        targets += 1
    return AreaEstimate(revenue=total, targets=targets, moves=moves_total, error_cells2=e)



def wide_area_profit(request: ProfitRequest) -> ProfitReply:
    if request.wide_mapped is None:
        return ProfitReply(behaviour=WAE, utility=0.0)
    geometry = MapGeometry(*request.geometry)
    motion = params_from_text(request.robot_toml)
    stats = parse_exploration_stats(request.robot_toml)
    economy = request.economy
    pose = pose_of(request.pose)
    e0 = error_magnitude_cells2(request.cov_xy_m2, cell_m=geometry.cell_m)
    traversable = _traversable(request)
    here = tuple(request.local_index)
    n = geometry.maps_per_axis
    step_m = geometry.step_cells * geometry.cell_m
    max_forward = motion.forward_calibration(motion.max_burst_us).delta_fwd_m
    best: tuple[float, ProfitReply] | None = None
    evaluated = 0
    routes = Routes(request, traversable)
    inner = -1
    for radius in search_radii(n, widen=routes.terrain is not None):
        for i, j in ring(here, inner, radius, n):
            mapped = float(request.wide_mapped[j, i])
            far_enough = max(abs(i - here[0]), abs(j - here[1])) >= MIN_DISTANCE_MAPS
            if not far_enough or request.wide_blocked[j, i] or mapped >= stats.explored_threshold:
                continue
            evaluated += 1
            route = routes.to((i, j))
            if route is None:
                continue
            goal, route_m = route
            if request.region is not None and not in_square(centre_of(geometry, (i, j)), request.region):
                continue  # in a coalition, only areas inside its supervision area (4.2.5, adopt)
            forwards = int(math.ceil(route_m / max_forward))
            moves = forwards + int(math.ceil(forwards * ROTATIONS_PER_FORWARD))
            heading = math.atan2(goal[1] - pose.y_m, goal[0] - pose.x_m)
            cov = np.array(request.cov_xy_m2, dtype=np.float64) + forwards * straight_move_increment(motion,
                                                                                                     heading)
            e1 = error_magnitude_cells2(cov, cell_m=geometry.cell_m)
            if e1 > economy.emax:
                continue
            area = estimate_area(mapped_fraction=mapped, cov=cov, heading_rad=heading, request=request)
            if area.targets == 0:
                continue
            # Fig. 4.16: the ratio is the area's expected share over the cost of the trip there.
            energy = (forwards * motion.battery_forward_j + (moves - forwards) * motion.battery_rotation_j
                      + moves * motion.battery_idle_j)
            profit = profit_data(gross=economy.ks * area.revenue,
                                 probability=success_probability(goal, pose, list(request.others_m)),
                                 delta_error_cells2=e1 - e0, delta_battery=energy / motion.battery_capacity_j,
                                 ticks=moves, economy=economy)
            value = utility(profit)
            if best is not None and value <= best[0]:
                continue
            best = (value, ProfitReply(
                behaviour=WAE, utility=value, profit=profit,
                navigation=NavigationData(target_point=goal, navigation_type="follow_path",
                                          leeway_m=0.5 * step_m),
                target=(i, j), extra={"planned_moves": float(moves), "expected_error_cells2": e1,
                                      "area_revenue": area.revenue, "area_targets": float(area.targets)}))
        if best is not None and best[0] > 0.0:
            break
        inner = radius
    if best is None or best[0] <= 0.0:
        return ProfitReply(behaviour=WAE, utility=0.0, evaluated=evaluated)
    reply = best[1]
    navigation = dataclasses.replace(reply.navigation,
                                     waypoints_m=routes.waypoints(reply.navigation.target_point))
    return dataclasses.replace(reply, navigation=navigation, evaluated=evaluated)
