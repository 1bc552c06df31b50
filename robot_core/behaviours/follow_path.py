"""FOLLOW_PATH (4.2.4–4.3, figs. 4.8 and 4.26): drive to a point around what the robot has seen.

A low-level behaviour that other behaviours push above themselves with
``Check(Outcome.REQUIRE, require="FOLLOW_PATH", navigation=NavigationData(target_point=goal,
leeway_m=...))`` when a straight plan will not do. Every iteration it replans
with ``planning.route.local_path`` on the current local map, so an obstacle
seen on the way (the map grows as the robot senses) makes it plan around
(fig. 4.26, "updates its path dynamically upon observing an obstacle"). It then
makes one move toward the first waypoint: a rotation step while the waypoint's
bearing is more than half a step off the heading, else the longest forward
burst (up to the waypoint) that ``move_is_clear`` allows. Where that burst
would pass within the robot's position error of a known obstacle, it creeps:
a bump stops the robot anywhere along its burst, so the shorter the burst, the
less a bump costs it in accuracy.

Given a way (``NavigationData.waypoints_m``, e.g. a wide-area route over known
terrain), it drives for each corner in turn, and for the goal from the last one.
It succeeds within the leeway of the goal, or, for a goal outside the local
map, on reaching the local map's known-free place closest to it (the calling
behaviour decides what next, e.g. move on to the next local map). It fails when
a goal inside the local map cannot be reached on known free terrain, after
MAX_ITERATIONS, or when the bumper has fired MAX_CONTACTS times (each bump marks
an obstacle on the map it plans on, so it first tries around it).
"""

from __future__ import annotations

import math

from agora.robot_core.behaviours.names import BehaviourName
from dataclasses import dataclass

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
from agora.robot_core.cells import is_mapped
from agora.robot_core.geometry import error_ellipse, wrap_angle
from agora.robot_core.local_map import LocalMap
from agora.robot_core.motion import Move
from agora.robot_core.planning.clearance import move_is_clear, passes_near_obstacle
from agora.robot_core.planning.route import LocalPlan, plan_local
from agora.robot_core.planning.simple import max_forward_m

MAX_ITERATIONS = 60
"""Give up after this many iterations."""
MAX_CONTACTS = 3
"""Give up when the bumper has fired this many times."""
FORWARD_FRACTIONS = (1.0, 0.75, 0.5, 0.25, 0.0)
"""Shares of the wanted distance tried, longest first, when a forward move is not clear
(0 is the shortest burst the motors make)."""

CREEP_MARGIN_M = 0.06
"""Most room a forward burst keeps off known obstacles for the robot's position error [m]."""

MAX_ESCAPE_TURNS = 8
"""Rotation steps in a full turn, about; after that the way is blocked."""
WAYPOINT_PASSED_M = 0.2
"""A corner of the navigation's way (``NavigationData.waypoints_m``) counts as passed this near."""
FAILURES_KEY: MemoryKey[int] = MemoryKey("follow_path.failures")
"""How many times FOLLOW_PATH has failed so far: the behaviour that pushed it compares counts."""
Point = tuple[float, float]


@dataclass
class FollowPathState(BehaviourState):
    """One drive of FOLLOW_PATH."""

    waypoint: int | None = None
    """The corner of the navigation's way driven for (None: not chosen yet)."""
    via: tuple[Point, Point] | None = None
    """(the reachable place nearest an aim it cannot reach, that aim): held on to while it stays reachable."""
    contacts: int = 0
    """Bumps so far."""
    stuck: bool = False
    """Turned full circle without a clear heading."""
    escape_turn: int | None = None
    """The way it turns to escape a blocked heading (±1), while it does."""
    escape_turns: int = 0
    """Rotation steps of the current escape."""


def goal_of(entry: StackEntry) -> tuple[float, float] | None:
    """The point to reach: the navigation's target point, else its destination's position."""
    navigation = entry.navigation
    if navigation.target_point is not None:
        return (float(navigation.target_point[0]), float(navigation.target_point[1]))
    if navigation.destination is not None:
        return (navigation.destination.x_m, navigation.destination.y_m)
    return None


def planning_map(ctx: RobotContext) -> LocalMap:
    """The map to plan paths on: the wider navigation map when the robot has one, else its local map."""
    return ctx.nav_map if ctx.nav_map is not None else ctx.local_map


def inside_local_map(ctx: RobotContext, point_m: tuple[float, float]) -> bool:
    area = planning_map(ctx)
    geometry = area.geometry
    ix0, iy0 = geometry.origin_cells(area.index)
    gx, gy = geometry.cell_of(*point_m)
    side = geometry.local_cells
    return 0 <= gx - ix0 < side and 0 <= gy - iy0 < side


def next_corner(way: list[tuple[float, float]], at: tuple[float, float]) -> int:
    """The index of the corner of ``way`` to drive for from ``at``: the end of the stretch of the way nearest
    ``at``, or its start if ``at`` lies before it. A behaviour that pushes FOLLOW_PATH again on the same way
    (the next leg of a trip) carries on from where the robot is, not from the way's first corner."""
    best, index = math.inf, 0
    for k in range(len(way) - 1):
        (ax, ay), (bx, by) = way[k], way[k + 1]
        dx, dy = bx - ax, by - ay
        length2 = dx * dx + dy * dy
        t = 0.0 if length2 == 0.0 else min(max(((at[0] - ax) * dx + (at[1] - ay) * dy) / length2, 0.0), 1.0)
        gap = math.hypot(ax + t * dx - at[0], ay + t * dy - at[1])
        if gap < best:
            best, index = gap, k if t == 0.0 else k + 1
    return index


def remaining_m(way: list[tuple[float, float]], at: tuple[float, float]) -> float:
    """How far it is from ``at`` to the end of ``way``, carrying on from its nearest stretch (``next_corner``)."""
    if not way:
        return 0.0
    k = next_corner(way, at)
    return math.dist(at, way[k]) + sum(math.dist(a, b) for a, b in zip(way[k:], way[k + 1:], strict=False))


class FollowPath(Behaviour):
    name = BehaviourName.FOLLOW_PATH
    level = "low"
    profit_centric = False
    handles_contact = True  # a bump marks an obstacle on the planning map: replan around it
    State = FollowPathState

    def triggered(self, ctx: RobotContext) -> bool:
        return False  # only ever pushed by another behaviour's REQUIRE

    def _aim(self, ctx: RobotContext, entry: StackEntry, goal: tuple[float, float]) -> tuple[float, float]:
        """Where to drive now: the next corner of the navigation's way not yet passed, else the goal."""
        way = entry.navigation.waypoints_m
        state = entry.state_as(FollowPathState)
        if state.waypoint is None:
            state.waypoint = next_corner(way, (ctx.pose.x_m, ctx.pose.y_m))
        index = state.waypoint
        while index < len(way) - 1 and math.hypot(way[index][0] - ctx.pose.x_m,
                                                  way[index][1] - ctx.pose.y_m) <= WAYPOINT_PASSED_M:
            index += 1
        state.waypoint = index
        return (float(way[index][0]), float(way[index][1])) if index < len(way) - 1 else goal

    def _plan(self, ctx: RobotContext, entry: StackEntry, aim: tuple[float, float]) -> LocalPlan:
        """A plan toward ``aim``; toward an aim it cannot reach, to the reachable place nearest it, held on to.

        The planning map is the robot's neighbourhood, which shifts as the robot crosses from one local map to
        the next, and with it which reachable place is nearest a far aim. Replanning afresh each iteration, a
        robot on the border between two local maps turned back and forth between two such places for 60
        iterations at a time. So the place chosen first stays the target (``FollowPathState.via``) until the robot
        is there or the map no longer lets it reach it; only then is the nearest place chosen again."""
        start = (ctx.pose.x_m, ctx.pose.y_m)
        area = planning_map(ctx)
        radius = ctx.motion.body_radius_m
        near_m = ctx.motion.base_move.delta_fwd_m
        state = entry.state_as(FollowPathState)
        via = state.via
        if via is not None and via[1] == aim and math.dist(start, via[0]) > near_m and inside_local_map(ctx, via[0]):
            plan = plan_local(area, start, via[0], radius_m=radius)
            if (plan.waypoints_m is not None and plan.best_distance_m <= near_m
                    and math.dist(start, plan.best_m) > near_m):
                return plan
        state.via = None
        plan = plan_local(area, start, aim, radius_m=radius)
        if plan.waypoints_m is not None and plan.best_distance_m > near_m:
            state.via = (plan.best_m, aim)
        return plan

    def check_state(self, ctx: RobotContext, entry: StackEntry) -> Check:
        goal = goal_of(entry)
        if goal is None:
            return Check(Outcome.FAILURE, "no goal")
        state = entry.state_as(FollowPathState)
        if ctx.contact:
            state.contacts += 1
        if state.contacts >= MAX_CONTACTS:
            return Check(Outcome.FAILURE, f"bumper contact {MAX_CONTACTS} times")
        distance = math.hypot(goal[0] - ctx.pose.x_m, goal[1] - ctx.pose.y_m)
        if distance <= entry.navigation.leeway_m:
            return Check(Outcome.SUCCESS, f"at the goal ({distance:.3f} m)")
        if state.stuck:
            return Check(Outcome.FAILURE, "turned full circle without a clear heading towards the path")
        if ctx.tick - entry.adopted_tick >= MAX_ITERATIONS:
            return Check(Outcome.FAILURE, f"too many iterations, {distance:.3f} m from the goal")
        # The shortest burst overshoots anything nearer, so that near counts as there.
        near_m = ctx.motion.base_move.delta_fwd_m
        while True:
            aim = self._aim(ctx, entry, goal)
            plan = self._plan(ctx, entry, aim)
            at_best = math.hypot(plan.best_m[0] - ctx.pose.x_m, plan.best_m[1] - ctx.pose.y_m) <= near_m
            if aim == goal or not (plan.waypoints_m is None or at_best):
                break
            state.waypoint = (state.waypoint or 0) + 1  # no nearer to this corner of the way: on to the next
        if plan.waypoints_m is None or at_best:
            entry.plan_m = []
            return self._no_nearer(ctx, entry, goal, plan, distance)
        entry.plan_m = [(ctx.pose.x_m, ctx.pose.y_m), *plan.waypoints_m]
        return CONTINUE

    @staticmethod
    def _no_nearer(ctx: RobotContext, entry: StackEntry, goal: Point, plan: LocalPlan, distance: float) -> Check:
        """No plan brings the robot nearer the goal: done if the goal lies beyond what it knows, else failed."""
        if not inside_local_map(ctx, goal):
            return Check(Outcome.SUCCESS, f"closest known-free place to a goal outside the local map "
                                          f"({distance:.3f} m away)")
        if not is_mapped(planning_map(ctx).cell_value_at(*goal)):
            return Check(Outcome.SUCCESS, f"closest known-free place to an unexplored goal "
                                          f"({distance:.3f} m away)")
        if plan.best_distance_m <= entry.navigation.leeway_m:
            return Check(Outcome.FAILURE, f"the goal is nearer than the shortest burst but outside "
                                          f"the leeway ({distance:.3f} m away)")
        return Check(Outcome.FAILURE, f"goal unreachable on known free terrain ({distance:.3f} m away)")

    def handle_failure(self, ctx: RobotContext, entry: StackEntry) -> StackOp:
        # The behaviour that asked for the path learns of it here (see WIDE_AREA_EXPLORATION.check_state).
        FAILURES_KEY.set(ctx.memory, FAILURES_KEY.get(ctx.memory, 0) + 1)
        return StackOp.POP

    def next_move(self, ctx: RobotContext, entry: StackEntry) -> Move | None:
        goal = goal_of(entry)
        if goal is None:
            return None
        plan = self._plan(ctx, entry, self._aim(ctx, entry, goal))
        if not plan.waypoints_m:
            entry.plan_m = []
            return None
        start = (ctx.pose.x_m, ctx.pose.y_m)
        entry.plan_m = [start, *plan.waypoints_m]
        wx, wy = aim_point(start, plan.waypoints_m, ctx.motion.base_move.delta_fwd_m)
        distance = math.hypot(wx - start[0], wy - start[1])
        error = wrap_angle(math.atan2(wy - start[1], wx - start[0]) - ctx.pose.theta_rad)
        direction = 1 if error >= 0.0 else -1
        half_step = 0.5 * abs(ctx.motion.nominal_rotation(direction).delta_orient_rad)
        state = entry.state_as(FollowPathState)
        escape = state.escape_turn
        if abs(error) <= half_step:
            # Driving off-axis by `error`, the waypoint is nearest after d·cos(error).
            move = self._clear_forward(ctx, distance * math.cos(error))
            if move is not None:
                state.escape_turn, state.escape_turns = None, 0
                return move
            # Blocked on the heading that faces the waypoint: turn away, and keep turning
            # the same way (turning back would face the same blocked heading again).
            if state.escape_turn is None:
                state.escape_turn = direction
            return self._escape(state, state.escape_turn)
        if escape is not None:
            # Escaping a blocked heading: take any clear move on this one that still gets nearer.
            along = distance * math.cos(error)
            if along >= ctx.motion.base_move.delta_fwd_m:
                move = self._clear_forward(ctx, along)
                if move is not None:
                    state.escape_turn, state.escape_turns = None, 0
                    return move
            return self._escape(state, escape)
        return Move.rotate(direction)

    @staticmethod
    def _escape(state: FollowPathState, direction: int) -> Move | None:
        """Turn on looking for a clear heading, but never more than a full turn."""
        state.escape_turns += 1
        if state.escape_turns > MAX_ESCAPE_TURNS:
            state.stuck = True
            return None
        return Move.rotate(direction)

    def _clear_forward(self, ctx: RobotContext, distance_m: float) -> Move | None:
        """The longest forward burst up to distance_m whose expected path is clear, or None.

        Where that burst would pass within the robot's position error (1σ, at most CREEP_MARGIN_M)
        of a known obstacle, it takes the longest burst that keeps that margin, else the shortest
        clear one: a bump stops the robot anywhere along the burst, so a short one costs it
        little accuracy, and a long one much (``estimation.dead_reckon``)."""
        wanted = min(distance_m, max_forward_m(ctx.motion))
        start = (ctx.pose.x_m, ctx.pose.y_m)
        area = planning_map(ctx)
        body = ctx.motion.body_radius_m
        margin = min(error_ellipse(ctx.cov_xy_m2)[0], CREEP_MARGIN_M)
        tried: set[int] = set()
        shortest = None
        for fraction in FORWARD_FRACTIONS:
            burst = ctx.motion.burst_for_distance(fraction * wanted)
            if burst in tried:
                continue
            tried.add(burst)
            move = Move.forward(burst)
            end = ctx.motion.expected_pose(ctx.pose, move)
            if not move_is_clear(area, start, (end.x_m, end.y_m), radius_m=body):
                continue
            if margin <= 0.0 or not passes_near_obstacle(area, start, (end.x_m, end.y_m), radius_m=body + margin):
                return move
            shortest = move
        return shortest


def aim_point(start: tuple[float, float], waypoints: list[tuple[float, float]],
              near_m: float) -> tuple[float, float]:
    """The first waypoint at least near_m away (the shortest burst would overshoot nearer ones), else the last."""
    for point in waypoints:
        if math.hypot(point[0] - start[0], point[1] - start[1]) >= near_m:
            return point
    return waypoints[-1]
