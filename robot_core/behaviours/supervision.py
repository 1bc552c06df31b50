"""SUPERVISION (5.2.2, fig. 5.6): stand still as a landmark for a partner, for a share of its revenue.

calculate_profit values supervision areas (3 × 3 local maps around a local map
near the robot) as fig. 5.6 does: the partner explores the least-mapped local
maps of the area (the wide-area statistics give its moves and cells per
local-area target, 4.2.5), then closes its loop; the close-loop profit is what
its data earns more at the adjusted error than at the dead-reckoned one; the
supervisor assumes a winning bid of 0.5 of that. Its costs are the trip to the
area's centre and standing there while the partner works (time and idle
battery; standing still adds no error). Areas that crowd a coalition's
(``schemas.coalition.crowds``) are skipped: the arbiter would not fill them, and
a proposal there would only keep the robot from a better one elsewhere.

The robot does not adopt SUPERVISION from this evaluation: in COLLABORATION
mode a better SUPERVISION option becomes a proposal to the Coalition Arbiter
(``robot_core.collaboration``), and the behaviour is pushed when the coalition
forms. It then drives to the area's centre, stands still there with
``is_at_destination`` set, and ends when its partners have left.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from agora.robot_core.behaviours.base import (
    CONTINUE,
    LEAVE_KEY,
    Behaviour,
    BehaviourState,
    Check,
    Outcome,
    RobotContext,
    StackEntry,
    StackOp,
)
from agora.robot_core.behaviours.follow_path import FAILURES_KEY
from agora.robot_core.behaviours.names import BehaviourName
from agora.robot_core.behaviours.wide_area_exploration import (
    WideAreaExploration,
    centre_of,
    straight_move_increment,
)
from agora.robot_core.economy import map_revenue, profit_data, utility
from agora.robot_core.exploration_stats import parse_exploration_stats
from agora.robot_core.geometry import error_magnitude_cells2
from agora.robot_core.local_map import MapGeometry
from agora.robot_core.loop_closing import closable_at_emax, correction_cov
from agora.robot_core.loop_params import parse_loop_params
from agora.robot_core.motion import MotionParams, params_from_text
from agora.robot_core.planning.simple import max_forward_m
from agora.robot_core.planning.terrain import distances_from, terrain_cell
from agora.robot_core.wire import pose_of
from agora.schemas.coalition import CoalitionRegion, crowds
from agora.schemas.compute import NavigationData, ProfitReply, ProfitRequest

INITIAL_SHARE = 0.5
"""The share of the partner's close-loop revenue a supervisor assumes it will win (5.2.2)."""
SEARCH_RADIUS_MAPS = 4
"""Supervision areas are centred on local maps within this many grid steps (as wide-area targets are)."""
MAPS_TO_EXPLORE = 3
MAX_TARGETS_PER_MAP = 12
ROTATIONS_PER_FORWARD = 0.5
ARRIVED_M = 0.15
MAX_COALITION_TICKS = 800
"""A supervisor leaves a coalition that has lasted this long."""
MAX_LEGS = 4
"""FOLLOW_PATH legs towards the area's centre after which the supervisor stands where it is."""


@dataclass
class SupervisionState(BehaviourState):
    """One coalition supervised."""

    coalition: str | None = None
    """The coalition this adoption supervises."""
    standing: bool = False
    """At its post: the landmark stands still."""
    legs: int = 0
    """FOLLOW_PATH legs pushed towards the area's centre."""
    failures_at_leg: int | None = None
    """FOLLOW_PATH's failure count when the last leg was pushed (``follow_path.FAILURES_KEY``)."""


@dataclass(frozen=True)
class PartnerEstimate:
    """What a partner is expected to do and earn in a supervision area (fig. 5.6)."""

    moves: float
    """Moves it makes: travel, local-area targets and the return to close the loop."""
    cells: float
    """Cells it maps."""
    revenue: float
    """What that data earns after the loop close."""
    gain: float
    """What the loop close adds to it (closeLoopProfit)."""
    error_cells2: float
    """Mean error magnitude of its adjusted data."""


def trip(motion: MotionParams, cov: np.ndarray, start: tuple[float, float], goal: tuple[float, float], *,
         stop_short_m: float = 0.0, length_m: float | None = None) -> tuple[int, int, np.ndarray]:
    """(forward moves, all moves, covariance on arrival) of a straight trip towards ``goal``,
    ending ``stop_short_m`` before it; or of a way ``length_m`` long (a route round walls)."""
    if length_m is None:
        length_m = math.hypot(goal[0] - start[0], goal[1] - start[1])
    distance = max(0.0, length_m - stop_short_m)
    forwards = int(math.ceil(distance / max_forward_m(motion)))
    moves = forwards + int(math.ceil(forwards * ROTATIONS_PER_FORWARD))
    heading = math.atan2(goal[1] - start[1], goal[0] - start[0])
    return forwards, moves, cov + forwards * straight_move_increment(motion, heading)


def area_maps(request: ProfitRequest, centre: tuple[int, int]) -> list[tuple[int, int]]:
    """The least-mapped local maps of the 3 × 3 area around ``centre`` still worth exploring."""
    assert request.wide_mapped is not None
    stats = parse_exploration_stats(request.robot_toml)
    n = request.wide_mapped.shape[0]
    maps = [(float(request.wide_mapped[j, i]), (i, j))
            for j in range(max(0, centre[1] - 1), min(n, centre[1] + 2))
            for i in range(max(0, centre[0] - 1), min(n, centre[0] + 2))
            if request.wide_mapped[j, i] < stats.explored_threshold
            and not (request.wide_blocked is not None and request.wide_blocked[j, i])]
    return [index for _, index in sorted(maps)[:MAPS_TO_EXPLORE]]


def partner_estimate(request: ProfitRequest, centre: tuple[int, int], *, start_cov: np.ndarray,
                     supervisor_cov: np.ndarray) -> PartnerEstimate:
    """Fig. 5.6's partner: explore the area's best local maps, then close the loop on the supervisor."""
    motion = params_from_text(request.robot_toml)
    stats = parse_exploration_stats(request.robot_toml)
    loop = parse_loop_params(request.robot_toml)
    geometry = MapGeometry(*request.geometry)
    economy = request.economy
    assert request.wide_mapped is not None
    cells_per_map = geometry.local_cells * geometry.local_cells
    step = straight_move_increment(motion, 0.0)
    cov = np.array(start_cov, dtype=np.float64)
    # (cells, dead-reckoned error, moves made) per local-area target, in order.
    targets: list[tuple[float, float, float]] = []
    moves = 0.0
    for index in area_maps(request, centre):
        moves += geometry.step_cells * geometry.cell_m / max_forward_m(motion) * (1 + ROTATIONS_PER_FORWARD)
        p = float(request.wide_mapped[index[1], index[0]])
        for _ in range(MAX_TARGETS_PER_MAP):
            if p >= stats.explored_threshold:
                break
            cells, n = stats.per_target(p)
            if cells <= 0.0:
                break
            moves += n
            cov = cov + round(n) * step
            targets.append((cells, error_magnitude_cells2(cov, cell_m=geometry.cell_m), moves))
            p += cells / cells_per_map
    side_m = 1.5 * geometry.step_cells * geometry.cell_m
    moves += side_m / max_forward_m(motion) * (1 + ROTATIONS_PER_FORWARD)  # back to the supervisor
    # The partner's heading when it comes back is not known: the observer's frame is the world's.
    end_cov = correction_cov(supervisor_cov, loop.relative_cov_m2, 0.0)
    revenue = gain = error_sum = cells_sum = 0.0
    for cells, e_dr, made in targets:
        e_adj = min(e_dr, error_magnitude_cells2(end_cov + (moves - made) * loop.step_cov_m2,
                                                 cell_m=geometry.cell_m))
        after = map_revenue(cells, e_adj, km=economy.km, emax=economy.emax)
        revenue += after
        gain += after - map_revenue(cells, e_dr, km=economy.km, emax=economy.emax)
        error_sum += cells * e_adj
        cells_sum += cells
    return PartnerEstimate(moves=moves, cells=cells_sum, revenue=revenue, gain=gain,
                           error_cells2=error_sum / cells_sum if cells_sum else 0.0)


def partner_cov(cov: np.ndarray, emax: float, cell_m: float) -> np.ndarray:
    """A partner's covariance: this robot's, grown (isotropically) to half of emax if it is below."""
    e = error_magnitude_cells2(cov, cell_m=cell_m)
    target = 0.5 * emax
    if e >= target:
        return cov
    # error magnitude = sqrt(det C) / cell², so adding s·I to an isotropic C scales it to the target.
    grown: np.ndarray = cov + np.eye(2) * max(target * cell_m * cell_m - math.sqrt(max(np.linalg.det(cov), 0.0)),
                                              0.0)
    return grown


class Supervision(Behaviour):
    name = BehaviourName.SUPERVISION
    level = "high"
    profit_centric = True
    State = SupervisionState

    def profit_request(self, ctx: RobotContext) -> ProfitRequest:
        """The wide-area grid is what fig. 5.6 needs: the same request WIDE_AREA_EXPLORATION makes."""
        return dataclasses.replace(WideAreaExploration().profit_request(ctx), behaviour=self.name,
                                   taken_areas=list(ctx.taken_areas))

    def calculate_profit(self, request: ProfitRequest) -> ProfitReply:
        if request.wide_mapped is None:
            return ProfitReply(behaviour=self.name, utility=0.0)
        motion = params_from_text(request.robot_toml)
        geometry = MapGeometry(*request.geometry)
        economy = request.economy
        pose = pose_of(request.pose)
        cov0 = np.asarray(request.cov_xy_m2, dtype=np.float64)
        e0 = error_magnitude_cells2(cov0, cell_m=geometry.cell_m)
        here = (request.local_index[0], request.local_index[1])
        n = geometry.maps_per_axis
        best: tuple[float, ProfitReply] | None = None
        evaluated = 0
        terrain = request.wide_terrain
        reached = None if terrain is None else distances_from(
            terrain, terrain_cell(pose.x_m, pose.y_m, cell_m=geometry.cell_m, shape=terrain.shape)) >= 0
        for j in range(max(1, here[1] - SEARCH_RADIUS_MAPS), min(n - 1, here[1] + SEARCH_RADIUS_MAPS + 1)):
            for i in range(max(1, here[0] - SEARCH_RADIUS_MAPS), min(n - 1, here[0] + SEARCH_RADIUS_MAPS + 1)):
                if request.wide_blocked is not None and request.wide_blocked[j, i]:
                    continue
                goal = centre_of(geometry, (i, j))
                area = CoalitionRegion(centre_x_m=goal[0], centre_y_m=goal[1])
                if any(crowds(area, taken, cell_m=geometry.cell_m) for taken in request.taken_areas):
                    continue  # the arbiter would fill no proposal there: another coalition explores it
                if reached is not None and not reached[terrain_cell(*goal, cell_m=geometry.cell_m,
                                                                    shape=reached.shape)[::-1]]:
                    continue  # over terrain: not on known ground it can reach (it would stand at a wall)
                forwards, moves, cov1 = trip(motion, cov0, (pose.x_m, pose.y_m), goal)
                e1 = error_magnitude_cells2(cov1, cell_m=geometry.cell_m)
                if e1 > economy.emax:
                    continue
                evaluated += 1
                # The partner is assumed halfway into its error budget, where independent robots'
                # data sits on average (table 5.3: avg map error about emax / 2).
                partner = partner_estimate(request, (i, j), start_cov=partner_cov(cov0, economy.emax, geometry.cell_m),
                                           supervisor_cov=cov1)
                if partner.gain <= 0.0:
                    continue
                standing = partner.moves
                energy = (forwards * motion.battery_forward_j + (moves - forwards) * motion.battery_rotation_j
                          + (moves + standing) * motion.battery_idle_j)
                # closeLoopProfit: the adjusted data is bought anew once the preliminary revenue is handed
                # back (5.2.3), and the supervisor's share is of that payment.
                profit = profit_data(gross=INITIAL_SHARE * partner.revenue, probability=1.0,
                                     delta_error_cells2=e1 - e0, delta_battery=energy / motion.battery_capacity_j,
                                     ticks=moves + standing, economy=economy)
                value = utility(profit)
                if best is not None and value <= best[0]:
                    continue
                best = (value, ProfitReply(
                    behaviour=self.name, utility=value, profit=profit, target=(i, j),
                    navigation=NavigationData(target_point=goal, navigation_type="follow_path", leeway_m=ARRIVED_M),
                    extra={"supervisor_cost": profit.resource_cost, "partner_moves": partner.moves,
                           "partner_gain": partner.gain, "expected_error_cells2": e1}))
        if best is None or best[0] <= 0.0:
            return ProfitReply(behaviour=self.name, utility=0.0, evaluated=evaluated)
        return dataclasses.replace(best[1], evaluated=evaluated)

    # ------------------------------------------------------------ execution

    def adopt(self, ctx: RobotContext, reply: ProfitReply | None) -> StackEntry:
        entry = super().adopt(ctx, reply)
        if ctx.coalition is not None:
            entry.state_as(SupervisionState).coalition = ctx.coalition.coalition_id
            region = ctx.coalition.region
            entry.navigation = NavigationData(target_point=(region.centre_x_m, region.centre_y_m),
                                              navigation_type="follow_path", leeway_m=ARRIVED_M)
        return entry

    def check_state(self, ctx: RobotContext, entry: StackEntry) -> Check:
        state = entry.state_as(SupervisionState)
        if ctx.coalition is None or ctx.coalition.coalition_id != state.coalition:
            return Check(Outcome.SUCCESS, "the partners left")
        if ctx.tick - entry.adopted_tick > MAX_COALITION_TICKS:
            return Check(Outcome.FAILURE, "the coalition lasted too long")
        if state.standing:
            ctx.at_destination = True
            return CONTINUE
        goal = entry.navigation.target_point
        assert goal is not None
        failures = FAILURES_KEY.get(ctx.memory, 0)
        arrived = math.hypot(goal[0] - ctx.pose.x_m, goal[1] - ctx.pose.y_m) <= ARRIVED_M
        at_leg = failures if state.failures_at_leg is None else state.failures_at_leg
        given_up = state.legs > 0 and (failures > at_leg or state.legs >= MAX_LEGS)
        if arrived or given_up:
            if not closable_at_emax(ctx.cov_xy_m2, ctx.robot_toml, emax_cells2=ctx.economy.emax,
                                    cell_m=ctx.local_map.geometry.cell_m):
                # The way here (bumps, mostly) cost more error than the proposal reckoned with.
                return Check(Outcome.FAILURE, f"too uncertain to be a landmark ({ctx.error_cells2:.1f} cells²)")
            # Where the robot stands is the landmark: partners use the pose it reports.
            state.standing = True
            ctx.at_destination = True
            return CONTINUE
        state.legs += 1
        state.failures_at_leg = failures
        return Check(Outcome.REQUIRE, "to the supervision area's centre", require=BehaviourName.FOLLOW_PATH,
                     navigation=entry.navigation)

    def handle_failure(self, ctx: RobotContext, entry: StackEntry) -> StackOp:
        LEAVE_KEY.set(ctx.memory, entry.state_as(SupervisionState).coalition or "")
        return StackOp.POP
