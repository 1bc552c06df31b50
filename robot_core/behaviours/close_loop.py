"""CLOSE_LOOP (5.2.3): return into view of the supervisor and remove the error of the path.

An explorer in a coalition values a loop close by what adjusting its path
would earn: for every scan since its last known pose, the revenue its data
earns at the adjusted error less what it earns (or, above emax, fails to earn)
at the dead-reckoned one; less the share it bid to the supervisor. The
adjusted errors come from ``loop_closing.adjust_path`` with the correction the
supervisor's pose and the relative-localisation covariance would give. The
resources are those of the trip back into view of the supervisor.

Once adopted it drives (FOLLOW_PATH) to within reach of the supervisor and
to a spot with a clear line of sight to it (no wall mapped between), then
plans with the accurate planner to put the centre of its view on the
supervisor, or at least turns to face it. When the camera shows the supervisor
it stands still for up to ``VIEWS_PER_CLOSE`` views, then asks the robot to
close the loop on all of them (``ctx.loop_closes``): the robot corrects its
pose, adjusts and redraws its path and resubmits the maps as updated. When the supervisor is not
where it should be, RECONNAISSANCE searches for it; if that fails too, the
loop close fails.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from agora.robot_core.behaviours.base import (
    CONTINUE,
    LEAVE_KEY,
    Behaviour,
    BehaviourState,
    Check,
    MemoryKey,
    Outcome,
    RobotContext,
    StackEntry,
    StackOp,
)
from agora.robot_core.behaviours.names import BehaviourName
from agora.robot_core.behaviours.follow_path import FAILURES_KEY, planning_map, remaining_m
from agora.robot_core.behaviours.supervision import trip
from agora.robot_core.bresenham import line_cells
from agora.robot_core.cells import is_free, is_occupied
from agora.robot_core.economy import map_revenue, profit_data, utility
from agora.robot_core.geometry import Pose, error_magnitude_cells2
from agora.robot_core.local_map import LocalMap
from agora.robot_core.loop_closing import VIEWS_PER_CLOSE, adjust_path, correction_cov, worth_closing
from agora.robot_core.loop_params import parse_loop_params
from agora.robot_core.motion import MotionParams, Move, params_from_text
from agora.robot_core.planning.clearance import move_is_clear
from agora.robot_core.planning.route import passable_cells, reachable_from
from agora.robot_core.planning.select import plan_for
from agora.robot_core.planning.terrain import distances_from, terrain_cell, viewing_cell, waypoints_to
from agora.robot_core.planning.simple import rotation_steps, view_distance_m
from agora.robot_core.wire import pose_of
from agora.schemas.compute import NavigationData, ProfitReply, ProfitRequest
from agora.schemas.robot import RobotSighting

REACH_M = 0.7
"""Within this distance of the supervisor the view planner takes over from FOLLOW_PATH."""
VIEW_LEEWAY_M = 0.06
"""How close the view centre must come to the supervisor."""
MAX_ITERATIONS = 150
MIN_GAIN = 1e-6
MIN_TRAIL_SCANS = 40
"""A loop is worth closing only after this many scans since the last known pose."""
MAX_FAILED_LEGS = 3
"""FOLLOW_PATH may fail this often (the map changed under the plan) before the robot searches instead."""
MIN_PROGRESS_M = 0.05
"""A leg of FOLLOW_PATH must bring the robot this much nearer the supervisor, or it searches."""
MAX_FAILURES = 2
"""After this many failed loop closes in one coalition the explorer leaves it."""
FAILED_KEY: MemoryKey[dict[str, int]] = MemoryKey("close_loop.failures")
"""Failed loop closes per coalition: after MAX_FAILURES the explorer asks to leave it."""
SPOT_LEEWAY_M = 0.06
"""How near a viewing spot FOLLOW_PATH must bring an explorer that is already near its supervisor."""
WAY_LEEWAY_M = 0.15
"""How near the end of its way over terrain (a place in view of the supervisor) FOLLOW_PATH must bring the robot."""
SUPERVISOR_KEEP_OFF = 2.2
"""The supervisor is not in the explorer's map: keep this many body radii off its reported position."""


@dataclass
class CloseLoopState(BehaviourState):
    """One return to the supervisor."""

    supervisor: str = ""
    """The supervisor to close the loop on (the coalition's when adopted)."""
    views: list[tuple[RobotSighting, Pose]] = field(default_factory=list)
    """Each sighting of the supervisor with the robot's estimated pose when it was taken."""
    view_tick: int | None = None
    """The tick of the latest view (one view per iteration)."""
    searched: bool = False
    """RECONNAISSANCE was pushed: if the supervisor is still not found, the close fails."""
    in_view: bool = False
    """Facing the supervisor from near, with a clear line of sight: it should show."""
    legs: int = 0
    """FOLLOW_PATH legs pushed towards a place in view of the supervisor."""
    failed_legs: int = 0
    """Of those, the ones FOLLOW_PATH failed."""
    failures_at_leg: int | None = None
    """FOLLOW_PATH's failure count when the last leg was pushed (``follow_path.FAILURES_KEY``)."""
    goal_at_leg: tuple[float, float] | None = None
    """Where the last leg was to go."""
    distance_at_leg: float = 0.0
    """How far the robot was from it then [m]."""


def trail_of(request: ProfitRequest) -> tuple[list[Pose], list[np.ndarray], np.ndarray] | None:
    """The path a loop close would adjust: poses, covariances and cells per scan."""
    if request.trail_poses is None or request.trail_covs is None or request.trail_cells is None:
        return None
    if len(request.trail_poses) == 0:
        return None
    poses = [Pose(float(x), float(y), float(t)) for x, y, t in request.trail_poses]
    return poses, [np.asarray(c, dtype=np.float64) for c in request.trail_covs], np.asarray(request.trail_cells)


def adjustment_gain(request: ProfitRequest, corrected_cov_m2: np.ndarray) -> float:
    """What the path's data would earn more after the adjustment (3.2.2, 5.2.3)."""
    trail = trail_of(request)
    if trail is None:
        return 0.0
    poses, covs, cells = trail
    cell_m = request.geometry[4]
    economy = request.economy
    step_cov = parse_loop_params(request.robot_toml).step_cov_m2
    adjusted = adjust_path(poses, covs, poses[-1], corrected_cov_m2, step_cov_m2=step_cov)
    gain = 0.0
    for n, cov, after in zip(cells, covs, adjusted.error_cells2(cell_m=cell_m), strict=False):
        if n <= 0:
            continue
        before = error_magnitude_cells2(cov, cell_m=cell_m)
        gain += (map_revenue(float(n), after, km=economy.km, emax=economy.emax)
                 - map_revenue(float(n), before, km=economy.km, emax=economy.emax))
    return gain


def viewing_spot(area: LocalMap, supervisor_m: tuple[float, float], robot_m: tuple[float, float],
                 motion: MotionParams, *, sight: LocalMap | None = None) -> tuple[float, float] | None:
    """The known-free place nearest the robot from which the supervisor is within camera range and sight.

    Cells of ``area`` between the camera's near and far range of the supervisor that
    the robot can drive to over known free ground, with no wall mapped between them and
    the supervisor on ``sight`` (default ``area``: a map without other robots drawn in as
    obstacles); None if the map holds none.
    """
    g = area.geometry
    ix0, iy0 = g.origin_cells(area.index)
    side = g.local_cells
    passable = passable_cells(area, radius_m=motion.body_radius_m)
    rx, ry = g.cell_of(*robot_m)
    start = (rx - ix0, ry - iy0)
    if not (0 <= start[0] < side and 0 <= start[1] < side):
        return None
    passable[start[1], start[0]] = True
    clear = reachable_from(passable, start)
    ys, xs = np.nonzero(clear)
    if xs.size == 0:
        return None
    x_m = (xs + ix0 + 0.5) * g.cell_m
    y_m = (ys + iy0 + 0.5) * g.cell_m
    to_supervisor = np.hypot(x_m - supervisor_m[0], y_m - supervisor_m[1])
    usable = (to_supervisor >= motion.camera_near_m) & (to_supervisor <= motion.camera_far_m)
    if not usable.any():
        return None
    to_robot = np.hypot(x_m - robot_m[0], y_m - robot_m[1])
    order = np.argsort(np.where(usable, to_robot, np.inf), kind="stable")[:int(usable.sum())]
    sight = area if sight is None else sight
    for known in (True, False):  # a sight line known to be free; else one with no wall mapped on it
        for best in order:
            spot = (float(x_m[best]), float(y_m[best]))
            if sight_line(sight, spot, supervisor_m, motion, known=known):
                return spot
    return None


def sight_line(area: LocalMap, robot_m: tuple[float, float], supervisor_m: tuple[float, float],
               motion: MotionParams, *, known: bool = True) -> bool:
    """Whether ``area`` shows free ground all the way from the robot to the supervisor's body
    (``known``), or at least no wall mapped between them."""
    g = area.geometry
    ix0, iy0 = g.origin_cells(area.index)
    start, end = g.cell_of(*robot_m), g.cell_of(*supervisor_m)
    body = int(math.ceil(motion.body_radius_m / g.cell_m)) + 1
    return in_sight(area.grid, (start[0] - ix0, start[1] - iy0), (end[0] - ix0, end[1] - iy0),
                    stop_short_cells=body, known=known)


def in_sight(grid: np.ndarray, start: tuple[int, int], end: tuple[int, int], *, stop_short_cells: int,
             known: bool) -> bool:
    """Whether the line from ``start`` to ``end`` (grid cells), short of ``end``'s last ``stop_short_cells``,
    is mapped free (``known``) or at least not mapped occupied: what a wall between the two would hide.
    Cells off the grid count as unmapped."""
    line = line_cells(start[0], start[1], end[0], end[1])
    line = line[:max(len(line) - stop_short_cells, 0)]
    height, width = grid.shape
    inside = (line[:, 0] >= 0) & (line[:, 0] < width) & (line[:, 1] >= 0) & (line[:, 1] < height)
    cells = grid[line[inside, 1], line[inside, 0]]
    if known:
        return bool(inside.all() and is_free(cells).all())
    return not bool(is_occupied(cells).any())


def way_into_view(request: ProfitRequest, supervisor_m: tuple[float, float]) -> list[tuple[float, float]]:
    """Over terrain: the way over known free ground to the nearest place with the supervisor in camera range and
    no wall between (``terrain.viewing_cell``): where the robot is, the way's corners and its end; [] without
    terrain, when the robot is in such a place already, or when no such place is reached (then the straight
    approach and RECONNAISSANCE are all there is).

    The way starts where the robot is: round a wall it doubles back, and its last stretch runs close to the
    start on the wall's other side, so without its first stretch the robot would seem to be nearly there
    (``follow_path.next_corner``)."""
    terrain = request.wide_terrain
    if terrain is None:
        return []
    motion = params_from_text(request.robot_toml)
    cell_m = request.geometry[4]
    start = terrain_cell(request.pose.x_m, request.pose.y_m, cell_m=cell_m, shape=terrain.shape)
    distance = distances_from(terrain, start)
    cell = viewing_cell(terrain, distance, supervisor_m, near_m=motion.camera_near_m, far_m=motion.camera_far_m,
                        cell_m=cell_m)
    if cell is None or cell == start:
        return []
    return [(request.pose.x_m, request.pose.y_m), *waypoints_to(distance, cell, cell_m=cell_m)]


class CloseLoop(Behaviour):
    name = BehaviourName.CLOSE_LOOP
    level = "high"
    profit_centric = True
    State = CloseLoopState

    def profit_request(self, ctx: RobotContext) -> ProfitRequest:
        """Over terrain (``--routes terrain``) the request carries the aggregator's terrain cells: the way back
        into view of the supervisor goes round the walls between."""
        request = ctx.profit_request(self.name)
        if ctx.wide_area is None or ctx.wide_area.terrain is None:
            return request
        return dataclasses.replace(request, wide_terrain=ctx.wide_area.terrain)

    def calculate_profit(self, request: ProfitRequest) -> ProfitReply:
        if (not request.supervisor or not request.supervisor_ready or request.supervisor_pose is None
                or request.supervisor_cov_xy_m2 is None):
            return ProfitReply(behaviour=self.name, utility=0.0)
        if request.trail_poses is None or len(request.trail_poses) < MIN_TRAIL_SCANS:
            return ProfitReply(behaviour=self.name, utility=0.0)  # explore first (5.2.2: n local maps)
        motion = params_from_text(request.robot_toml)
        economy = request.economy
        cell_m = request.geometry[4]
        pose, sup = pose_of(request.pose), pose_of(request.supervisor_pose)
        heading = math.atan2(sup.y_m - pose.y_m, sup.x_m - pose.x_m)
        cov = np.asarray(request.cov_xy_m2, dtype=np.float64)
        way = way_into_view(request, (sup.x_m, sup.y_m))
        if way:
            # The way ends in view of the supervisor: it is the whole trip.
            length = sum(math.dist(a, b) for a, b in zip(way, way[1:], strict=False))
            forwards, moves, arrival_cov = trip(motion, cov, (pose.x_m, pose.y_m), (sup.x_m, sup.y_m),
                                                length_m=length)
        else:
            forwards, moves, arrival_cov = trip(motion, cov, (pose.x_m, pose.y_m), (sup.x_m, sup.y_m),
                                                stop_short_m=view_distance_m(motion))
        moves += 2  # and the final view plan
        e0 = error_magnitude_cells2(cov, cell_m=cell_m)
        e1 = error_magnitude_cells2(arrival_cov, cell_m=cell_m)
        if not worth_closing(arrival_cov, request.supervisor_cov_xy_m2, request.robot_toml, heading_rad=heading,
                             cell_m=cell_m):
            # Back at the supervisor the close would be refused (check_state): explore on until it is worth it.
            return ProfitReply(behaviour=self.name, utility=0.0)
        relative = parse_loop_params(request.robot_toml).relative_cov_m2
        gain = adjustment_gain(request, correction_cov(request.supervisor_cov_xy_m2, relative, heading))
        if gain <= MIN_GAIN:
            return ProfitReply(behaviour=self.name, utility=0.0)
        energy = (forwards * motion.battery_forward_j + (moves - forwards) * motion.battery_rotation_j
                  + moves * motion.battery_idle_j)
        profit = profit_data(gross=gain, probability=1.0, expenditure=gain * request.loop_share,
                             delta_error_cells2=e1 - e0, delta_battery=energy / motion.battery_capacity_j,
                             ticks=moves, economy=economy)
        return ProfitReply(behaviour=self.name, utility=utility(profit), profit=profit,
                           navigation=NavigationData(target_point=(sup.x_m, sup.y_m), navigation_type="accurate",
                                                     leeway_m=VIEW_LEEWAY_M, waypoints_m=way),
                           extra={"planned_moves": float(moves), "adjustment_gain": gain})

    # ------------------------------------------------------------ execution

    def adopt(self, ctx: RobotContext, reply: ProfitReply | None) -> StackEntry:
        entry = super().adopt(ctx, reply)
        entry.state_as(CloseLoopState).supervisor = ctx.coalition.supervisor if ctx.coalition else ""
        return entry

    def _supervisor_xy(self, ctx: RobotContext) -> tuple[float, float] | None:
        state = ctx.supervisor_state
        return None if state is None else (state.pose.x_m, state.pose.y_m)

    def check_state(self, ctx: RobotContext, entry: StackEntry) -> Check:
        state = entry.state_as(CloseLoopState)
        supervisor = state.supervisor
        if ctx.coalition is None or ctx.coalition.supervisor != supervisor:
            return Check(Outcome.FAILURE, "the coalition ended")
        if ctx.loop_closes or ctx.trail_poses is None or len(ctx.trail_poses) < MIN_TRAIL_SCANS:
            return Check(Outcome.SUCCESS, "the loop is closed already")
        viewing = self._check_views(ctx, state)
        if viewing is not None:
            return viewing
        target = self._supervisor_xy(ctx)
        if target is None:
            return Check(Outcome.FAILURE, "the supervisor is not reporting")
        if state.searched:
            return Check(Outcome.FAILURE, "reconnaissance did not find the supervisor")
        if ctx.tick - entry.adopted_tick > MAX_ITERATIONS:
            return Check(Outcome.FAILURE, "too many iterations")
        here = (ctx.pose.x_m, ctx.pose.y_m)
        distance = math.hypot(target[0] - here[0], target[1] - here[1])
        if distance > REACH_M or not sight_line(ctx.local_map, here, target, ctx.motion):
            # Far, or near with no known-free line of sight (a wall may stand between): drive to a viewing spot;
            # over terrain, along the way round the walls to its end first.
            return self._approach(ctx, entry, target, distance)
        if state.in_view:
            return self._search(state, target, "the supervisor is not where it should be")
        return CONTINUE

    def _check_views(self, ctx: RobotContext, state: CloseLoopState) -> Check | None:
        """Take a view of the supervisor when the camera shows it; close on the views once there are enough
        or it went out of view; stand still for the next one. None: no view yet."""
        views = state.views
        seen = next((s for s in ctx.sightings if s.rid == state.supervisor), None)
        if seen is not None and state.view_tick != ctx.tick:
            state.view_tick = ctx.tick
            views.append((seen, ctx.pose))
        if not views:
            return None
        if seen is not None and len(views) < VIEWS_PER_CLOSE:
            return CONTINUE  # standing still for the next view (next_move)
        # Enough views, or the supervisor went out of view: close on what was seen.
        supervisor_state = ctx.supervisor_state
        if supervisor_state is None:
            return Check(Outcome.FAILURE, "the supervisor is not reporting")
        if not worth_closing(ctx.cov_xy_m2, supervisor_state.cov_xy_m2, ctx.robot_toml,
                             heading_rad=ctx.pose.theta_rad, cell_m=ctx.local_map.geometry.cell_m):
            return Check(Outcome.FAILURE, f"supervisor {state.supervisor} is not accurate enough to close on")
        ctx.loop_closes.append((state.supervisor, list(views)))
        return Check(Outcome.SUCCESS, f"saw supervisor {state.supervisor} ({len(views)} views)")

    def _approach(self, ctx: RobotContext, entry: StackEntry, target: tuple[float, float], distance: float) -> Check:
        """The next leg of FOLLOW_PATH towards a place in view of the supervisor, or a search when the legs
        make no headway."""
        state = entry.state_as(CloseLoopState)
        here = (ctx.pose.x_m, ctx.pose.y_m)
        way = entry.navigation.waypoints_m
        along = remaining_m(way, here)
        on_way = along > WAY_LEEWAY_M
        failures = FAILURES_KEY.get(ctx.memory, 0)
        at_leg = failures if state.failures_at_leg is None else state.failures_at_leg
        if state.legs and failures > at_leg:
            state.failed_legs += 1
            if state.failed_legs >= MAX_FAILED_LEGS:
                return self._search(state, target, "no path to the supervisor")
        elif state.goal_at_leg is not None:
            previous = state.goal_at_leg
            left = along if on_way else math.hypot(previous[0] - here[0], previous[1] - here[1])
            if left > state.distance_at_leg - MIN_PROGRESS_M:
                return self._search(state, target, "no nearer to a place in sight of the supervisor")
        if on_way:
            goal, left = way[-1], along
            navigation = NavigationData(target_point=goal, navigation_type="follow_path", leeway_m=WAY_LEEWAY_M,
                                        waypoints_m=way)
        else:
            area = planning_map(ctx)  # other robots are drawn in as obstacles there: sight lines use the local map
            goal = viewing_spot(area, target, here, ctx.motion, sight=ctx.local_map) or target
            left = math.hypot(goal[0] - here[0], goal[1] - here[1])
            navigation = NavigationData(target_point=goal, navigation_type="follow_path",
                                        leeway_m=SPOT_LEEWAY_M if distance <= REACH_M else 0.15)
        state.legs += 1
        state.failures_at_leg = failures
        state.goal_at_leg = goal
        state.distance_at_leg = left
        return Check(Outcome.REQUIRE, "drive towards the supervisor", require=BehaviourName.FOLLOW_PATH,
                     navigation=navigation)

    @staticmethod
    def _search(state: CloseLoopState, target: tuple[float, float], why: str) -> Check:
        state.searched = True
        return Check(Outcome.REQUIRE, why, require=BehaviourName.RECONNAISSANCE,
                     navigation=NavigationData(target_point=target, navigation_type="follow_path", leeway_m=0.15))

    def next_move(self, ctx: RobotContext, entry: StackEntry) -> Move | None:
        target = self._supervisor_xy(ctx)
        state = entry.state_as(CloseLoopState)
        if target is None or state.views:
            return None

        keep_off_m = SUPERVISOR_KEEP_OFF * ctx.motion.body_radius_m  # not in the map: do not drive into it

        def is_clear(start: tuple[float, float], end: tuple[float, float]) -> bool:
            return (math.hypot(end[0] - target[0], end[1] - target[1]) >= keep_off_m
                    and move_is_clear(planning_map(ctx), start, end, radius_m=ctx.motion.body_radius_m))

        plan = plan_for("accurate", ctx.pose, target, ctx.motion, leeway_m=VIEW_LEEWAY_M, is_clear=is_clear)
        if plan is not None and plan.moves:
            return plan.moves[0]
        # No plan puts the view centre on the supervisor from here (too near, say): at least face it.
        steps = rotation_steps(ctx.pose, target, ctx.motion)
        if steps:
            return Move.rotate(1 if steps > 0 else -1)
        state.in_view = True  # it should show now, or cannot be brought into view from here
        return None

    def handle_failure(self, ctx: RobotContext, entry: StackEntry) -> StackOp:
        coalition = ctx.coalition.coalition_id if ctx.coalition is not None else ""
        failures = FAILED_KEY.setdefault(ctx.memory, {})
        failures[coalition] = failures.get(coalition, 0) + 1
        if coalition and failures[coalition] >= MAX_FAILURES:
            # Lost: the supervisor cannot be found again. Free both robots (3.2.1, leave requests).
            LEAVE_KEY.set(ctx.memory, coalition)
        return StackOp.POP
