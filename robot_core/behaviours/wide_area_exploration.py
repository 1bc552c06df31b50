"""WIDE_AREA_EXPLORATION (4.2.5): go to another local map worth exploring.

Targets are local maps. calculate_profit estimates, for each nearby local map
that is not explored yet and not reported unreachable, the route over the
wide-area grid (local maps with known free terrain), the moves and the error on
arrival, and then, with the iterative estimate of fig. 4.16 over the
platform's exploration statistics, the revenue the local-area targets there
will earn. The wide-area target's gross profit is the share ks of that
revenue, which those local-area targets will owe it (revenue sharing).

Once adopted, the behaviour pushes FOLLOW_PATH towards the target area and
re-checks en route (explored by another robot meanwhile; a path much longer
than planned). On arrival it opens an exploration session: local-area targets
whose centre lies in that local map attribute ks of their revenue to it, until
another session replaces it or the robot leaves the area, through the
behaviour control's profit-allocated and local-map-changed handlers. A target that
cannot be reached is reported to the aggregator, which keeps one bit per area.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import cast

import numpy as np

from agora.robot_core.behaviours.base import (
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
from agora.robot_core.behaviours.follow_path import FAILURES_KEY
from agora.robot_core.behaviours.names import BehaviourName
from agora.robot_core.economy import profit_data, utility
from agora.robot_core.estimation import move_covariance
from agora.robot_core.exploration_stats import ExplorationStats, parse_exploration_stats
from agora.robot_core.geometry import error_magnitude_cells2, in_square, propagate_covariance
from agora.robot_core.local_map import MapGeometry
from agora.robot_core.motion import MotionParams, Move, params_from_text
from agora.robot_core.planning.route import coarse_route_steps
from agora.robot_core.planning.terrain import (
    TERRAIN_CELLS,
    distances_from,
    frontier,
    terrain_cell,
    terrain_centre,
    waypoints_to,
)
from agora.robot_core.wire import pose_of
from agora.schemas.compute import NavigationData, ProfitReply, ProfitRequest
from agora.schemas.mapping import BlockedReport

MIN_DISTANCE_MAPS = 2
"""Nearer local maps overlap the robot's own by two thirds or more: local-area exploration covers them."""
SEARCH_RADIUS_MAPS = 4
"""Local maps within this many grid steps are considered first (computation stays bounded)."""
WIDER_RADIUS_FACTOR = 2
"""Over known terrain, with nothing worth going to within a radius, the search widens by this factor, up to the
whole grid: a robot in a room it has explored would otherwise stand idle while a doorway leads on to unexplored
ground. Over local maps it does not: far routes over them mostly go through walls."""
MAX_ESTIMATE_STEPS = 60
ROTATIONS_PER_FORWARD = 0.9
"""Rotations needed per forward move along a route: FOLLOW_PATH made 155 rotations to 176 forward moves in a
one-robot mission on the office floor (seed 0, ks 0.3)."""
OVERRUN = 3.0
"""Give up when the trip takes this many times the planned moves."""
FAILED_KEY: MemoryKey[dict[tuple[int, int], int]] = MemoryKey("wide_area_exploration.failed")
"""Targets not offered again for FAILED_MEMORY_TICKS, with the tick: trips that failed, and areas reached (the
robot was brought there; exploring there is local-area exploration's now, and a robot that left such an area
unexplored should not be sent back to it at once)."""
FAILED_MEMORY_TICKS = 200
STATS_KEY: MemoryKey[list[tuple[int, int]]] = MemoryKey("wide_area_exploration.targets")
"""The wide-area targets the robot got to (a session opened), in order: table 4.4's "N wide-area targets"."""
LAE = BehaviourName.LOCAL_AREA_EXPLORATION


@dataclass
class ExplorationSession:
    """An exploration session (4.2.5): while it is open, local-area targets whose centre lies in ``area`` owe
    the wide-area target the share ``ks`` of their revenue (LOCAL_AREA_EXPLORATION reads it)."""

    index: tuple[int, int]
    """The wide-area target (a local map index)."""
    ks: float
    tick: int
    """When it opened."""
    area: tuple[float, float, float]
    """The target's local map: centre x, y and side [m]."""
    open: bool = True
    left_from: tuple[int, int] | None = None
    """Once closed: the local map the robot left the area from (its sale still pays the share)."""


SESSION_KEY: MemoryKey[ExplorationSession] = MemoryKey("wide_area_exploration.session")
"""Where WIDE_AREA_EXPLORATION keeps its current exploration session."""


@dataclass
class WideAreaState(BehaviourState):
    """One trip to a wide-area target."""

    planned_moves: int = 0
    """The moves the route took (the reply's ``planned_moves``)."""
    moves_at_adoption: int | None = None
    """The robot's move count when adopted."""
    legs: int = 0
    """FOLLOW_PATH legs pushed so far."""
    failures_at_leg: int = 0
    """FOLLOW_PATH's failure count when the last leg was pushed (``follow_path.FAILURES_KEY``)."""
    moves_at_last_leg: int | None = None
    """The robot's move count when the last leg was pushed."""
    unreachable: bool = False
    """No path to the target area: reported to the aggregator on failure."""


def search_radii(maps_per_axis: int, *, widen: bool) -> list[int]:
    """The radii [grid steps] searched in turn, each only if the nearer ones offered nothing."""
    radii = [SEARCH_RADIUS_MAPS]
    while widen and radii[-1] < maps_per_axis - 1:
        radii.append(min(radii[-1] * WIDER_RADIUS_FACTOR, maps_per_axis - 1))
    return radii


def ring(here: tuple[int, int], inner: int, outer: int, maps_per_axis: int) -> list[tuple[int, int]]:
    """Local maps ``(i, j)`` more than ``inner`` and at most ``outer`` grid steps from ``here`` (Chebyshev),
    row by row."""
    n = maps_per_axis
    return [(i, j) for j in range(max(0, here[1] - outer), min(n, here[1] + outer + 1))
            for i in range(max(0, here[0] - outer), min(n, here[0] + outer + 1))
            if max(abs(i - here[0]), abs(j - here[1])) > inner]


class Routes:
    """The way to each candidate area: over known terrain when the request carries the aggregator's terrain cells
    (``robot_core.planning.terrain``), else over local maps (A* over the traversable ones)."""

    def __init__(self, request: ProfitRequest, traversable: np.ndarray) -> None:
        self.geometry = MapGeometry(*request.geometry)
        self.pose = pose_of(request.pose)
        self.here = (request.local_index[0], request.local_index[1])
        self.traversable = traversable
        self.terrain = request.wide_terrain
        cell_m = self.geometry.cell_m
        if self.terrain is None:
            # Every candidate's coarse_route from the one start, in one pass (the same step counts).
            self.steps = coarse_route_steps(traversable, self.here)
        else:
            self.side_m = TERRAIN_CELLS * cell_m
            start = terrain_cell(self.pose.x_m, self.pose.y_m, cell_m=cell_m, shape=self.terrain.shape)
            self.distance = distances_from(self.terrain, start)
            # Where there is unseen ground to drive up to; without the layer, any reached ground.
            self.goals = (self.distance >= 0 if request.wide_unseen is None
                          else frontier(self.distance, request.wide_unseen))
            # The goal cells nearest_to would pick among, in its (row-major) order, found once per request.
            rows, cols = np.nonzero(self.goals & (self.distance >= 0))
            self._goal_cells = (rows, cols)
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
            steps = int(self.steps[index[1], index[0]])  # coarse_route with the goal map made traversable
            if steps < 0:
                return None
            straight = math.hypot(centre[0] - self.pose.x_m, centre[1] - self.pose.y_m)
            return centre, max(straight, steps * self.geometry.step_cells * self.geometry.cell_m)
        area = area_of(self.geometry, index)
        half = area[2] / 2
        xs, ys = self._centres
        inside = np.flatnonzero((np.abs(xs - area[0]) < half) & (np.abs(ys - area[1]) < half))
        if inside.size == 0:
            return None
        # nearest_to(distance, inside & goals, centre in terrain cells) over the goal cells alone.
        rows, cols = self._goal_cells[0][inside], self._goal_cells[1][inside]
        gap = np.hypot(cols + 0.5 - centre[0] / self.side_m, rows + 0.5 - centre[1] / self.side_m)
        best = int(np.argmin(gap))
        cell = (int(cols[best]), int(rows[best]))
        goal = terrain_centre(cell, cell_m=self.geometry.cell_m)
        straight = math.hypot(centre[0] - self.pose.x_m, centre[1] - self.pose.y_m)
        on = math.hypot(centre[0] - goal[0], centre[1] - goal[1])
        return goal, max(straight, float(self.distance[cell[1], cell[0]]) * self.side_m + on)

    def to_many(self, indices: list[tuple[int, int]]) -> list[tuple[tuple[float, float], float] | None]:
        """``to`` for each of these local maps; over terrain, the goal cells inside every area are found in one
        array pass (the same goals: the first nearest the centre, in the goal cells' order)."""
        if self.terrain is None or not indices:
            return [self.to(index) for index in indices]
        xs, ys = self._centres
        if xs.size == 0:
            return [None] * len(indices)
        areas = np.array([area_of(self.geometry, index) for index in indices], dtype=np.float64)
        half = areas[:, 2:3] / 2
        inside = (np.abs(xs[None, :] - areas[:, :1]) < half) & (np.abs(ys[None, :] - areas[:, 1:2]) < half)
        rows, cols = self._goal_cells
        gap = np.hypot(cols[None, :] + 0.5 - areas[:, :1] / self.side_m,
                       rows[None, :] + 0.5 - areas[:, 1:2] / self.side_m)
        best = np.argmin(np.where(inside, gap, np.inf), axis=1).tolist()
        found = cast(list[bool], inside.any(axis=1).tolist())
        routes: list[tuple[tuple[float, float], float] | None] = []
        for k, (x_m, y_m) in enumerate(areas[:, :2].tolist()):
            if not found[k]:
                routes.append(None)
                continue
            cell = (int(cols[best[k]]), int(rows[best[k]]))
            goal = terrain_centre(cell, cell_m=self.geometry.cell_m)
            straight = math.hypot(x_m - self.pose.x_m, y_m - self.pose.y_m)
            on = math.hypot(x_m - goal[0], y_m - goal[1])
            routes.append((goal, max(straight, float(self.distance[cell[1], cell[0]]) * self.side_m + on)))
        return routes

    def waypoints(self, goal: tuple[float, float]) -> list[tuple[float, float]]:
        """The way to a goal ``to`` gave, over terrain ([] over local maps: FOLLOW_PATH drives straight for it)."""
        if self.terrain is None:
            return []
        cell = terrain_cell(*goal, cell_m=self.geometry.cell_m, shape=self.terrain.shape)
        return waypoints_to(self.distance, cell, cell_m=self.geometry.cell_m)


def _traversable(request: ProfitRequest) -> np.ndarray:
    """Local maps the robot may route through: some terrain known, mostly free, not blocked."""
    mapped = request.wide_mapped
    occupied = request.wide_occupied
    blocked = request.wide_blocked
    assert mapped is not None and occupied is not None and blocked is not None
    traversable: np.ndarray = (mapped > 0.05) & (occupied < 0.5) & ~blocked
    return traversable


@dataclass(frozen=True)
class AreaEstimate:
    """What exploring an area is expected to bring (fig. 4.16)."""

    revenue: float
    targets: int
    moves: float
    error_cells2: float


_LONGEST: dict[int, tuple[MotionParams, float, np.ndarray]] = {}
"""id(motion) → (motion, longest forward distance, its [d, θ] covariance): the same for every heading."""


def straight_move_increment(motion: MotionParams, heading_rad: float) -> np.ndarray:
    """Covariance one longest forward move along ``heading_rad`` adds (eq. 2.5)."""
    entry = _LONGEST.get(id(motion))
    if entry is None or entry[0] is not motion:
        if len(_LONGEST) >= 16:
            _LONGEST.clear()
        cov = move_covariance(motion, Move.forward(motion.max_burst_us))
        cov.setflags(write=False)
        entry = _LONGEST[id(motion)] = (motion, motion.forward_calibration(motion.max_burst_us).delta_fwd_m, cov)
    return propagate_covariance(np.zeros((2, 2)), distance_m=entry[1], heading_rad=heading_rad, move_cov=entry[2])


def straight_move_increments(motion: MotionParams, headings_rad: list[float]) -> np.ndarray:
    """(K, 2, 2): straight_move_increment for each heading, in one stacked pass (the same operations: move_jacobian's
    entries, C + J C_move Jᵀ as a stacked matmul, then symmetrised)."""
    straight_move_increment(motion, 0.0)  # fills _LONGEST
    _, distance_m, move_cov = _LONGEST[id(motion)]
    jac = np.empty((len(headings_rad), 2, 2), dtype=np.float64)
    for k, heading in enumerate(headings_rad):
        cos_t, sin_t = math.cos(heading), math.sin(heading)
        jac[k] = ((cos_t, -distance_m * sin_t), (sin_t, distance_m * cos_t))
    out = np.zeros((2, 2)) + jac @ move_cov @ np.swapaxes(jac, 1, 2)
    increments: np.ndarray = 0.5 * (out + np.swapaxes(out, 1, 2))
    return increments


def estimate_area(*, mapped_fraction: float, cov: np.ndarray, heading_rad: float,
                  request: ProfitRequest, step: np.ndarray | None = None) -> AreaEstimate:
    """Fig. 4.16: iterate local-area targets until the area counts as explored, or the error passes emax.

    step: ``straight_move_increment(motion, heading_rad)`` if the caller has it already.
    The covariance is carried as four floats: the same IEEE operations as the 2×2
    arrays (k·step + cov elementwise, the determinant of error_magnitude_cells2),
    without numpy's per-call overhead in a loop of up to MAX_ESTIMATE_STEPS (issue 28).
    """
    stats = parse_exploration_stats(request.robot_toml)
    geometry = MapGeometry(*request.geometry)
    economy = request.economy
    # Straight moves of one kind add the same J C Jᵀ each (eq. 2.5), so k moves add k times it.
    if step is None:
        step = straight_move_increment(params_from_text(request.robot_toml), heading_rad)
    (s00, s01), (s10, s11) = np.asarray(step, dtype=np.float64).tolist()
    (c00, c01), (c10, c11) = np.asarray(cov, dtype=np.float64).tolist()
    total, targets, moves_total = 0.0, 0, 0.0
    cell2 = geometry.cell_m * geometry.cell_m
    e = math.sqrt(max(c00 * c11 - c01 * c10, 0.0)) / cell2  # error_magnitude_cells2
    km, emax = economy.km, economy.emax
    for cells, k, moves in _area_targets(stats, mapped_fraction, geometry.local_cells * geometry.local_cells):
        c00, c01, c10, c11 = c00 + k * s00, c01 + k * s01, c10 + k * s10, c11 + k * s11
        e = math.sqrt(max(c00 * c11 - c01 * c10, 0.0)) / cell2
        if e > emax or cells <= 0.0:
            break
        total += km * cells * (1.0 - e / emax)  # map_revenue: cells > 0 and e <= emax here
        moves_total += moves
        targets += 1
    return AreaEstimate(revenue=total, targets=targets, moves=moves_total, error_cells2=e)


_AREA_TARGETS: dict[tuple[int, float, int], tuple[ExplorationStats, list[tuple[float, float, float]]]] = {}


def _area_targets(stats: ExplorationStats, mapped_fraction: float,
                  cells_per_map: int) -> list[tuple[float, float, float]]:
    """(cells, float(round(moves)), moves) of the local-area targets fig. 4.16 iterates from ``mapped_fraction``
    until the area counts as explored: the part of estimate_area that does not depend on the error, memoised
    (unexplored areas share a mapped fraction of 0, and areas keep theirs from request to request)."""
    key = (id(stats), mapped_fraction, cells_per_map)
    entry = _AREA_TARGETS.get(key)
    if entry is not None and entry[0] is stats:
        return entry[1]
    steps: list[tuple[float, float, float]] = []
    p = mapped_fraction
    while p < stats.explored_threshold and len(steps) < MAX_ESTIMATE_STEPS:
        cells, moves = stats.per_target(p)
        steps.append((cells, float(round(moves)), moves))
        if cells <= 0.0:
            break  # estimate_area stops here whatever the error
        p += cells / cells_per_map
    if len(_AREA_TARGETS) >= 4096:
        _AREA_TARGETS.clear()
    _AREA_TARGETS[key] = (stats, steps)
    return steps


class _WideEvaluation:
    """What calculate_profit shares between the areas of one request (fig. 4.16): the routes from one start,
    and each ring's candidates rated together where arrays help (issue 28); the answers are the loop's."""

    def __init__(self, request: ProfitRequest, behaviour: str) -> None:
        self.request, self.behaviour = request, behaviour
        self.geometry = MapGeometry(*request.geometry)
        self.motion = motion = params_from_text(request.robot_toml)
        self.stats = parse_exploration_stats(request.robot_toml)
        self.pose = pose_of(request.pose)
        self.e0 = error_magnitude_cells2(request.cov_xy_m2, cell_m=self.geometry.cell_m)
        self.here = (request.local_index[0], request.local_index[1])
        self.routes = Routes(request, _traversable(request))
        self.max_forward = motion.forward_calibration(motion.max_burst_us).delta_fwd_m
        self.others_m = list(request.others_m)

    def areas(self, inner: int, radius: int) -> list[tuple[int, int]]:
        """The ring's local maps worth evaluating: far enough, not blocked, not yet explored."""
        request, here = self.request, self.here
        assert request.wide_mapped is not None and request.wide_blocked is not None
        chosen = []
        for i, j in ring(here, inner, radius, self.geometry.maps_per_axis):
            far_enough = max(abs(i - here[0]), abs(j - here[1])) >= MIN_DISTANCE_MAPS
            if far_enough and not request.wide_blocked[j, i] and float(request.wide_mapped[j, i]) < \
                    self.stats.explored_threshold:
                chosen.append((i, j))
        return chosen

    def rate(self, areas: list[tuple[int, int]]) -> list[tuple[float, ProfitReply]]:
        """(utility, reply) of every area that can be reached and priced, in the areas' order."""
        request, pose = self.request, self.pose
        trips = []
        for index, route in zip(areas, self.routes.to_many(areas), strict=True):
            if route is None:
                continue
            if request.region is not None and not in_square(centre_of(self.geometry, index), request.region):
                continue  # in a coalition, only areas inside its supervision area (4.2.5, adopt)
            goal, route_m = route
            forwards = int(math.ceil(route_m / self.max_forward))
            trips.append((index, goal, forwards, math.atan2(goal[1] - pose.y_m, goal[0] - pose.x_m)))
        if not trips:
            return []
        increments = straight_move_increments(self.motion, [trip[3] for trip in trips])
        forwards_each = np.array([trip[2] for trip in trips])
        covs = np.array(request.cov_xy_m2, dtype=np.float64) + forwards_each[:, None, None] * increments
        rated = []
        for k, (index, goal, forwards, heading) in enumerate(trips):
            option = self._option(index, goal, forwards, heading, covs[k], increments[k])
            if option is not None:
                rated.append(option)
        return rated

    def _option(self, index: tuple[int, int], goal: tuple[float, float], forwards: int, heading: float,
                cov: np.ndarray, increment: np.ndarray) -> tuple[float, ProfitReply] | None:
        request, motion, economy = self.request, self.motion, self.request.economy
        assert request.wide_mapped is not None
        e1 = error_magnitude_cells2(cov, cell_m=self.geometry.cell_m)
        if e1 > economy.emax:
            return None
        i, j = index
        area = estimate_area(mapped_fraction=float(request.wide_mapped[j, i]), cov=cov, heading_rad=heading,
                             request=request, step=increment)
        if area.targets == 0:
            return None
        # Fig. 4.16: the ratio is the area's expected share over the cost of the trip there.
        moves = forwards + int(math.ceil(forwards * ROTATIONS_PER_FORWARD))
        energy = (forwards * motion.battery_forward_j + (moves - forwards) * motion.battery_rotation_j
                  + moves * motion.battery_idle_j)
        profit = profit_data(gross=economy.ks * area.revenue,
                             probability=success_probability(goal, self.pose, self.others_m),
                             delta_error_cells2=e1 - self.e0, delta_battery=energy / motion.battery_capacity_j,
                             ticks=moves, economy=economy)
        value = utility(profit)
        step_m = self.geometry.step_cells * self.geometry.cell_m
        return value, ProfitReply(
            behaviour=self.behaviour, utility=value, profit=profit,
            navigation=NavigationData(target_point=goal, navigation_type="follow_path", leeway_m=0.5 * step_m),
            target=(i, j), extra={"planned_moves": float(moves), "expected_error_cells2": e1,
                                  "area_revenue": area.revenue, "area_targets": float(area.targets)})


class WideAreaExploration(Behaviour):
    name = BehaviourName.WIDE_AREA_EXPLORATION
    level = "high"
    profit_centric = True
    State = WideAreaState

    def profit_request(self, ctx: RobotContext) -> ProfitRequest:
        request = ctx.profit_request(self.name)
        if ctx.wide_area is None:
            return request
        failed = FAILED_KEY.setdefault(ctx.memory, {})
        blocked = np.array(ctx.wide_area.blocked, dtype=bool)
        for (i, j), tick in list(failed.items()):
            if ctx.tick - tick > FAILED_MEMORY_TICKS:
                del failed[(i, j)]
            else:
                blocked[j, i] = True
        return dataclasses.replace(request, wide_mapped=ctx.wide_area.mapped_fraction,
                                   wide_occupied=ctx.wide_area.occupied_fraction, wide_blocked=blocked,
                                   wide_terrain=ctx.wide_area.terrain, wide_unseen=ctx.wide_area.unseen)

    def calculate_profit(self, request: ProfitRequest) -> ProfitReply:
        if request.wide_mapped is None:
            return ProfitReply(behaviour=self.name, utility=0.0)
        job = _WideEvaluation(request, self.name)
        best: tuple[float, ProfitReply] | None = None
        evaluated = 0
        inner = -1
        for radius in search_radii(job.geometry.maps_per_axis, widen=job.routes.terrain is not None):
            areas = job.areas(inner, radius)
            evaluated += len(areas)
            for value, reply in job.rate(areas):
                if best is None or value > best[0]:
                    best = (value, reply)
            if best is not None and best[0] > 0.0:
                break
            inner = radius
        if best is None or best[0] <= 0.0:
            return ProfitReply(behaviour=self.name, utility=0.0, evaluated=evaluated)
        reply = best[1]
        assert reply.navigation.target_point is not None  # every candidate has its goal
        navigation = dataclasses.replace(reply.navigation,
                                         waypoints_m=job.routes.waypoints(reply.navigation.target_point))
        return dataclasses.replace(reply, navigation=navigation, evaluated=evaluated)

    # ------------------------------------------------------------ execution

    def adopt(self, ctx: RobotContext, reply: ProfitReply | None) -> StackEntry:
        entry = super().adopt(ctx, reply)
        state = entry.state_as(WideAreaState)
        state.planned_moves = int(reply.extra.get("planned_moves", 0)) if reply else 0
        state.moves_at_adoption = ctx.moves
        return entry

    def check_state(self, ctx: RobotContext, entry: StackEntry) -> Check:
        """En route (4.2.5): arrived once inside the target area; give up a trip that cannot get there."""
        assert entry.target is not None
        target = (entry.target[0], entry.target[1])
        if tuple(ctx.local_map.index) == target:
            return Check(Outcome.SUCCESS, f"arrived in local map {target}")
        if in_square((ctx.pose.x_m, ctx.pose.y_m), area_of(ctx.local_map.geometry, target)):
            # Its local-area targets are now in the robot's own local map (which overlaps it by 2/3 or more).
            return Check(Outcome.SUCCESS, f"inside the area of local map {target}")
        state = entry.state_as(WideAreaState)
        moves_at_adoption = ctx.moves if state.moves_at_adoption is None else state.moves_at_adoption
        moved = ctx.moves > moves_at_adoption
        if state.legs and FAILURES_KEY.get(ctx.memory, 0) > state.failures_at_leg:
            if not moved:
                state.unreachable = True
                return Check(Outcome.FAILURE, "no path to the target area")
            return Check(Outcome.FAILURE, "stopped at the edge of known terrain short of the target area")
        if ctx.wide_area is not None:
            i, j = target
            stats = parse_exploration_stats(ctx.robot_toml)
            if ctx.wide_area.mapped_fraction[j, i] >= stats.explored_threshold:
                return Check(Outcome.FAILURE, "explored by another robot meanwhile")
        used = ctx.moves - moves_at_adoption
        if used > OVERRUN * max(state.planned_moves, 4):
            return Check(Outcome.FAILURE, f"the trip took {used} moves, planned {state.planned_moves}")
        if state.legs and ctx.moves == state.moves_at_last_leg:
            # FOLLOW_PATH ended at the edge of known terrain without moving, short of the area.
            return Check(Outcome.FAILURE, "stopped at the edge of known terrain short of the target area")
        state.legs += 1
        state.moves_at_last_leg = ctx.moves
        state.failures_at_leg = FAILURES_KEY.get(ctx.memory, 0)
        return Check(Outcome.REQUIRE, "travel to the target area", require=BehaviourName.FOLLOW_PATH,
                     navigation=entry.navigation)

    def handle_success(self, ctx: RobotContext, entry: StackEntry) -> StackOp:
        """Open the exploration session: local-area targets in the target area owe ks of their revenue (4.2.5).

        The session covers the targets whose centre lies in the wide-area target's local map, however the
        robot's own local map re-centres while it explores there. It ends when another session replaces it,
        or when the robot's local map no longer overlaps the area (handleLocalMapChanged): it has left.
        """
        assert entry.target is not None
        index, ks = (entry.target[0], entry.target[1]), ctx.economy.ks
        STATS_KEY.setdefault(ctx.memory, []).append(index)
        FAILED_KEY.setdefault(ctx.memory, {})[index] = ctx.tick  # reached: not a wide-area target for a while
        geometry = ctx.local_map.geometry
        session = ExplorationSession(index=index, ks=ks, tick=ctx.tick, area=area_of(geometry, index))
        SESSION_KEY.set(ctx.memory, session)

        def current() -> bool:
            return SESSION_KEY.get(ctx.memory, None) is session

        def on_profit_allocated(allocation: dict[str, float], local_index: tuple[int, int]) -> bool:
            if not current():
                return True  # replaced by a newer session: done
            submitted = (local_index[0], local_index[1])
            if not session.open and submitted != session.left_from:
                return False  # closed: only the map it was left from is still to be paid for
            share = ks * area_overlap(geometry, submitted, index) * allocation.get(LAE, 0.0)
            if share > 0.0:
                allocation[LAE] = allocation.get(LAE, 0.0) - share
                allocation[self.name] = allocation.get(self.name, 0.0) + share
            return not session.open  # the last payment of a closed session ends the handler

        def on_local_map_changed(old: tuple[int, int], new: tuple[int, int]) -> bool:
            if not current() or not session.open:
                return True
            if area_overlap(geometry, (new[0], new[1]), index) > 0.0:
                return False  # still exploring in (or next to) the area
            session.open, session.left_from = False, (old[0], old[1])
            return True

        ctx.handlers.register("profit_allocated", on_profit_allocated)
        ctx.handlers.register("local_map_changed", on_local_map_changed)
        return StackOp.POP

    def handle_failure(self, ctx: RobotContext, entry: StackEntry) -> StackOp:
        if entry.target is not None:
            target = (entry.target[0], entry.target[1])
            FAILED_KEY.setdefault(ctx.memory, {})[target] = ctx.tick
            if entry.state_as(WideAreaState).unreachable:
                ctx.outbox.append(("map/blocked", BlockedReport(rid=ctx.rid, index=target)))
        return StackOp.POP




def area_overlap(geometry: MapGeometry, submitted: tuple[int, int], area: tuple[int, int]) -> float:
    """Fraction of local map ``submitted`` that lies in local map ``area`` (what of its revenue the area earned)."""
    side = geometry.local_cells
    dx = max(0, side - abs(submitted[0] - area[0]) * geometry.step_cells)
    dy = max(0, side - abs(submitted[1] - area[1]) * geometry.step_cells)
    return dx * dy / (side * side)


def centre_of(geometry: MapGeometry, index: tuple[int, int]) -> tuple[float, float]:
    """Centre of a local map [m] (the middle of its central block)."""
    ix0, iy0 = geometry.origin_cells(index)
    half = geometry.local_cells / 2
    return ((ix0 + half) * geometry.cell_m, (iy0 + half) * geometry.cell_m)


def area_of(geometry: MapGeometry, index: tuple[int, int]) -> tuple[float, float, float]:
    """The square a local map covers: centre x, y and side [m]."""
    x_m, y_m = centre_of(geometry, index)
    return (x_m, y_m, geometry.local_cells * geometry.cell_m)
