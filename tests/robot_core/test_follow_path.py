"""FOLLOW_PATH (4.2.4–4.3, fig. 4.26), run kinematically: each move is applied to the pose
with the calibration means (``MotionParams.expected_pose``), no simulator.

Local maps are drawn 14×14 characters for the 84×84 cells of local map (1, 1), each
character BLOCK × BLOCK cells: '.' free, '#' occupied, '?' unmapped. Rows are iy,
the first row being iy = 0 (south).
"""

from __future__ import annotations

import itertools
import math
import textwrap

import numpy as np

from agora.robot_core.behaviours import default_registry
from agora.robot_core.behaviours.base import (
    Behaviour,
    Check,
    Outcome,
    RobotContext,
    StackEntry,
)
from agora.robot_core.behaviours.follow_path import MAX_CONTACTS, MAX_ITERATIONS, FollowPath, next_corner
from agora.robot_core.bresenham import line_cells
from agora.robot_core.cells import UNMAPPED, is_free, is_occupied
from agora.robot_core.control import BehaviourControl
from agora.robot_core.geometry import Pose
from agora.robot_core.local_map import LocalMap
from agora.robot_core.planning.astar import inflate
from agora.robot_core.planning.route import radius_cells
from agora.schemas.compute import Economy, NavigationData
from tests.robot_core.common import FREE, GEOMETRY, MOTION, OCC, ROBOT_TOML

BLOCK = 6
ORIGIN_M = 28 * GEOMETRY.cell_m
"""World position of local map (1, 1)'s corner."""


def grid_from_art(art: str) -> np.ndarray:
    rows = textwrap.dedent(art).strip("\n").splitlines()
    values = {".": FREE, "#": OCC, "?": UNMAPPED}
    chars = np.array([[values[ch] for ch in row] for row in rows], dtype=np.uint8)
    assert chars.shape == (84 // BLOCK, 84 // BLOCK)
    return np.kron(chars, np.ones((BLOCK, BLOCK), dtype=np.uint8))


def at(col: float, row: float) -> tuple[float, float]:
    """World position of the centre of drawing character (col, row)."""
    side = BLOCK * GEOMETRY.cell_m
    return (ORIGIN_M + (col + 0.5) * side, ORIGIN_M + (row + 0.5) * side)


def ctx_for(local: LocalMap, pose: Pose, *, tick: int, contact: bool = False) -> RobotContext:
    return RobotContext(rid="r1", tick=tick, pose=pose, cov_xy_m2=np.zeros((2, 2)), error_cells2=0.0, battery=1.0,
                        local_map=local, motion=MOTION, robot_toml=ROBOT_TOML, economy=Economy(), contact=contact)


def entry_for(goal: tuple[float, float], *, leeway_m: float = 0.08, tick: int = 0) -> StackEntry:
    entry = FollowPath().adopt(ctx_for(LocalMap.empty(GEOMETRY, (1, 1)), Pose(1.0, 1.0, 0.0), tick=tick), None)
    entry.navigation = NavigationData(target_point=goal, leeway_m=leeway_m)
    return entry


def local_cell(x_m: float, y_m: float) -> tuple[int, int]:
    gx, gy = GEOMETRY.cell_of(x_m, y_m)
    return gx - 28, gy - 28


def run(local: LocalMap, pose: Pose, entry: StackEntry, *, on_tick=None):
    """Drive FOLLOW_PATH until it ends; returns (check, poses, paths seen, moves made)."""
    behaviour = FollowPath()
    poses, paths = [pose], []
    for moves, tick in enumerate(range(entry.adopted_tick + 1, entry.adopted_tick + MAX_ITERATIONS + 2)):
        if on_tick is not None:
            on_tick(tick, pose, entry, local)
        ctx = ctx_for(local, pose, tick=tick)
        check = behaviour.check_state(ctx, entry)
        if check.outcome is not Outcome.CONTINUE:
            return check, poses, paths, moves
        move = behaviour.next_move(ctx, entry)
        paths.append(list(entry.plan_m))
        assert move is not None
        pose = MOTION.expected_pose(pose, move)
        poses.append(pose)
    raise AssertionError("FOLLOW_PATH did not end within its iteration bound")


def assert_drove_on_free_cells(local: LocalMap, poses: list[Pose]) -> None:
    """Every straight stretch between poses crosses known free cells only, clear of obstacles."""
    r = radius_cells(MOTION.body_radius_m, GEOMETRY.cell_m)
    near = inflate(is_occupied(local.grid), r)
    for a, b in itertools.pairwise(poses):
        line = line_cells(*local_cell(a.x_m, a.y_m), *local_cell(b.x_m, b.y_m))
        assert is_free(local.grid[line[:, 1], line[:, 0]]).all()
        assert not near[line[:, 1], line[:, 0]].any()


WALL = """
    ..............
    ..............
    ..............
    ..............
    ......#.......
    ......#.......
    ......#.......
    ......#.......
    ......#.......
    ......#.......
    ......#.......
    ......#.......
    ..............
    ..............
"""


def test_reaches_a_goal_behind_a_wall_within_the_iteration_bound():
    local = LocalMap.from_base(GEOMETRY, (1, 1), grid_from_art(WALL))
    start, goal = at(3, 8), at(10, 8)
    entry = entry_for(goal)
    check, poses, paths, moves = run(local, Pose(*start, 0.0), entry)
    assert check.outcome is Outcome.SUCCESS, check.message
    end = poses[-1]
    assert math.hypot(end.x_m - goal[0], end.y_m - goal[1]) <= entry.navigation.leeway_m
    assert moves < MAX_ITERATIONS
    assert_drove_on_free_cells(local, poses)
    again = run(local, Pose(*start, 0.0), entry_for(goal))
    assert again[1] == poses  # deterministic
    # The first plan already goes around the wall's end, not through it.
    first = paths[0]
    assert any(y >= at(0, 12)[1] - 0.1 or y <= at(0, 4)[1] - 0.1 for _, y in first)


OPEN = "\n".join(["." * 14] * 14)


def test_replans_around_an_obstacle_seen_across_its_path():
    local = LocalMap.from_base(GEOMETRY, (1, 1), grid_from_art(OPEN))
    start, goal = at(2, 7), at(11, 7)
    entry = entry_for(goal)
    seen: dict[str, object] = {}

    def sense(tick, pose, entry, local):
        # After two moves the robot "sees" a wall across the straight line it is following.
        if tick == entry.adopted_tick + 3:
            seen["path_before"] = list(entry.plan_m)
            wall = np.zeros_like(local.grid, dtype=bool)
            wall[20:66, 48:54] = True
            local.grid[wall] = OCC
            seen["wall"] = wall
        elif tick == entry.adopted_tick + 4:
            seen["path_after"] = list(entry.plan_m)

    check, poses, _paths, _ = run(local, Pose(*start, 0.0), entry, on_tick=sense)
    assert check.outcome is Outcome.SUCCESS, check.message
    wall = seen["wall"]
    before, after = seen["path_before"], seen["path_after"]

    def crosses(path) -> bool:
        for a, b in itertools.pairwise(path):
            line = line_cells(*local_cell(*a), *local_cell(*b))
            if wall[line[:, 1], line[:, 0]].any():
                return True
        return False

    assert crosses(before) and not crosses(after)
    r = radius_cells(MOTION.body_radius_m, GEOMETRY.cell_m)
    near = inflate(wall, r)
    for a, b in itertools.pairwise(after):
        line = line_cells(*local_cell(*a), *local_cell(*b))
        assert not near[line[:, 1], line[:, 0]].any()
    assert_drove_on_free_cells(local, poses)
    end = poses[-1]
    assert math.hypot(end.x_m - goal[0], end.y_m - goal[1]) <= entry.navigation.leeway_m


def test_fails_cleanly_when_the_goal_is_enclosed():
    local = LocalMap.from_base(GEOMETRY, (1, 1), grid_from_art("""
        ..............
        ..............
        ..............
        ..............
        ........####..
        ........#..#..
        ........#..#..
        ........####..
        ..............
        ..............
        ..............
        ..............
        ..............
        ..............
    """))
    start, goal = at(2, 6), at(9.5, 5.5)
    check, poses, _, moves = run(local, Pose(*start, 0.0), entry_for(goal))
    assert check.outcome is Outcome.FAILURE and "unreachable" in check.message
    assert moves < MAX_ITERATIONS
    assert_drove_on_free_cells(local, poses)
    # It went as near as the box allows before giving up.
    end = poses[-1]
    assert math.hypot(end.x_m - goal[0], end.y_m - goal[1]) < math.dist(start, goal) - 0.4


def test_a_goal_outside_the_local_map_succeeds_at_the_closest_known_free_place():
    local = LocalMap.from_base(GEOMETRY, (1, 1), grid_from_art("""
        ??????????????
        ??????????????
        ??????????????
        ??????????????
        ??????????????
        ???........???
        ???........???
        ???........???
        ???........???
        ??????????????
        ??????????????
        ??????????????
        ??????????????
        ??????????????
    """))
    start = at(4, 7)
    goal = (ORIGIN_M + 84 * GEOMETRY.cell_m + 0.8, start[1])  # east of the local map
    check, poses, _, _ = run(local, Pose(*start, math.pi / 2), entry_for(goal))
    assert check.outcome is Outcome.SUCCESS and "outside" in check.message
    end = poses[-1]
    east_edge_m = at(10, 7)[0] + 0.5 * BLOCK * GEOMETRY.cell_m
    assert east_edge_m - MOTION.base_move.delta_fwd_m - 0.02 < end.x_m < east_edge_m
    assert_drove_on_free_cells(local, poses)


def test_survives_bumper_contacts_until_the_last_allowed_and_fails_without_a_goal():
    local = LocalMap.from_base(GEOMETRY, (1, 1), grid_from_art(OPEN))
    behaviour = FollowPath()
    assert behaviour.handles_contact  # the behaviour control leaves the bumps to it
    entry = entry_for(at(11, 7))
    pose = Pose(*at(2, 7), 0.0)
    for tick in range(1, MAX_CONTACTS):
        assert behaviour.check_state(ctx_for(local, pose, tick=tick, contact=True), entry).outcome is Outcome.CONTINUE
    failed = behaviour.check_state(ctx_for(local, pose, tick=MAX_CONTACTS, contact=True), entry)
    assert failed.outcome is Outcome.FAILURE and "bumper" in failed.message
    no_goal = FollowPath().adopt(ctx_for(local, pose, tick=0), None)
    assert behaviour.check_state(ctx_for(local, pose, tick=1), no_goal).outcome is Outcome.FAILURE
    assert not behaviour.triggered(ctx_for(local, pose, tick=1))


class GoFar(Behaviour):
    """A high-level behaviour that needs FOLLOW_PATH to take it to a point."""

    name = "GO_FAR"

    def check_state(self, ctx, entry):
        return Check(Outcome.REQUIRE, "path blocked", require="FOLLOW_PATH",
                     navigation=NavigationData(target_point=at(11, 7), leeway_m=0.1))


def test_a_require_pushes_follow_path_with_the_navigation_and_it_drives():
    registry = default_registry(discover=False)
    registry.register(FollowPath)
    registry.register(GoFar)
    control = BehaviourControl(registry, ["GO_FAR", "FOLLOW_PATH"])
    local = LocalMap.from_base(GEOMETRY, (1, 1), grid_from_art(WALL))
    ctx = ctx_for(local, Pose(*at(3, 8), 0.0), tick=1)
    control.stack.append(control.behaviour("GO_FAR").adopt(ctx, None))
    control.process(ctx)
    assert [e.name for e in control.stack] == ["AVAILABLE", "GO_FAR", "FOLLOW_PATH"]
    assert control.top.navigation.target_point == at(11, 7)
    move = control.act(ctx)
    assert move is not None and control.top.plan_m


def way_entry(way: list[tuple[float, float]], *, leeway_m: float = 0.08) -> StackEntry:
    entry = entry_for(way[-1], leeway_m=leeway_m)
    entry.navigation = NavigationData(target_point=way[-1], leeway_m=leeway_m, waypoints_m=way)
    return entry


def test_drives_for_each_corner_of_its_way_in_turn():
    local = LocalMap.from_base(GEOMETRY, (1, 1), grid_from_art(OPEN))
    start, corner, goal = at(2, 2), at(2, 11), at(11, 11)
    check, poses, _, _ = run(local, Pose(*start, 0.0), way_entry([corner, goal]))
    assert check.outcome is Outcome.SUCCESS, check.message
    assert math.hypot(poses[-1].x_m - goal[0], poses[-1].y_m - goal[1]) <= 0.08
    by_corner = min(math.hypot(p.x_m - corner[0], p.y_m - corner[1]) for p in poses)
    assert by_corner <= 0.2, "it went by the corner, not straight for the goal"
    straight = run(local, Pose(*start, 0.0), entry_for(goal))[1]
    assert min(math.hypot(p.x_m - corner[0], p.y_m - corner[1]) for p in straight) > 0.4


def test_a_corner_it_cannot_get_nearer_to_is_passed_over():
    boxed = [list(row) for row in OPEN.splitlines()]
    for col, row in ((6, 6), (7, 6), (8, 6), (6, 7), (8, 7), (6, 8), (7, 8), (8, 8)):
        boxed[row][col] = "#"
    local = LocalMap.from_base(GEOMETRY, (1, 1), grid_from_art("\n".join("".join(r) for r in boxed)))
    goal = at(11, 2)
    check, poses, _, _ = run(local, Pose(*at(2, 2), 0.0), way_entry([at(7, 7), goal]))
    assert check.outcome is Outcome.SUCCESS, check.message
    assert math.hypot(poses[-1].x_m - goal[0], poses[-1].y_m - goal[1]) <= 0.08


def test_a_second_leg_on_the_same_way_carries_on_from_where_the_robot_is():
    way = [at(2, 11), at(11, 11), at(11, 2)]
    assert next_corner(way, at(2, 2)) == 0, "before the way's first corner"
    assert next_corner(way, at(6, 11)) == 1, "between the first and second corners"
    assert next_corner(way, at(12, 6)) == 2
    local = LocalMap.from_base(GEOMETRY, (1, 1), grid_from_art(OPEN))
    check, poses, _, _ = run(local, Pose(*at(6, 11), 0.0), way_entry(way))
    assert check.outcome is Outcome.SUCCESS, check.message
    assert min(math.hypot(p.x_m - way[0][0], p.y_m - way[0][1]) for p in poses) > 0.3, "not back to the start"
    assert min(math.hypot(p.x_m - way[1][0], p.y_m - way[1][1]) for p in poses) <= 0.2


def test_an_uncertain_robot_creeps_where_its_burst_would_pass_within_its_error_of_a_wall():
    # A wall 2 cells beyond the body's reach north of the robot, the goal 0.6 m east along it. A bump
    # stops the robot anywhere along its burst, so an uncertain robot takes short bursts by the wall.
    grid = np.full((84, 84), FREE, np.uint8)
    start = Pose(ORIGIN_M + 0.3, ORIGIN_M + 0.8, 0.0)
    sx, sy = local_cell(start.x_m, start.y_m)
    grid[sy + math.ceil(MOTION.body_radius_m / GEOMETRY.cell_m) + 2, :] = OCC
    local = LocalMap.from_base(GEOMETRY, (1, 1), grid)
    goal = (start.x_m + 0.6, start.y_m)

    def first_burst(sigma_m: float) -> int:
        ctx = ctx_for(local, start, tick=1)
        ctx.cov_xy_m2 = np.eye(2) * sigma_m ** 2
        entry = entry_for(goal)
        assert FollowPath().check_state(ctx, entry).outcome is Outcome.CONTINUE
        move = FollowPath().next_move(ctx, entry)
        assert move is not None and move.kind == "forward"
        return move.burst_us

    assert first_burst(0.0) == MOTION.max_burst_us  # certain of itself, it drives as far as it may
    assert first_burst(0.005) == MOTION.max_burst_us  # 5 mm off: the wall is further than that
    assert first_burst(0.04) == 0  # 4 cm off: the shortest burst
    # Away from walls the same uncertain robot drives as far as it may.
    open_ctx = ctx_for(LocalMap.from_base(GEOMETRY, (1, 1), np.full((84, 84), FREE, np.uint8)), start, tick=1)
    open_ctx.cov_xy_m2 = np.eye(2) * 0.04 ** 2
    entry = entry_for(goal)
    FollowPath().check_state(open_ctx, entry)
    assert FollowPath().next_move(open_ctx, entry).burst_us == MOTION.max_burst_us


def test_toward_a_goal_it_cannot_reach_it_holds_on_to_the_nearest_place_it_chose_until_it_is_there():
    # The goal lies far east, beyond the map. At first the nearest reachable place to it is the east end of
    # the southern strip (rows 0-2). Then the map shows a strip further north (rows 9-10) whose east end is
    # nearer the goal (as the neighbourhood map does when the robot crosses into the next local map). The
    # robot keeps driving for the place it chose; only there does it choose again.
    first = grid_from_art("\n".join(["." * 14] * 3 + ["......????????"] * 11))
    later = first.copy()
    later[9 * BLOCK:11 * BLOCK, :] = FREE
    goal = at(40, 7)
    entry = entry_for(goal)
    pose = Pose(*at(2, 4), 0.0)

    def aims_at(grid: np.ndarray, pose: Pose) -> tuple[float, float]:
        ctx = ctx_for(LocalMap.from_base(GEOMETRY, (1, 1), grid), pose, tick=1)
        assert FollowPath().check_state(ctx, entry).outcome is Outcome.CONTINUE
        FollowPath().next_move(ctx, entry)
        return entry.plan_m[-1]

    south_end, north_end = at(13, 1), at(13, 10)
    assert math.dist(aims_at(first, pose), south_end) < 0.25
    assert math.dist(aims_at(later, pose), south_end) < 0.25  # not yet: it is not there
    there = Pose(*aims_at(later, pose), 0.0)
    assert math.dist(aims_at(later, there), north_end) < 0.25  # there: it chooses the nearer place now
