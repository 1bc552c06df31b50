"""Grid A*, inflation, string-pulling and the two route planners of FOLLOW_PATH (4.2.4–4.3).

Grids are inline ASCII: '.' free, '#' occupied, '?' unmapped, 'S' start, 'G' goal
(both free). Rows are iy and columns ix, the first row being iy = 0.
"""

from __future__ import annotations

import itertools
import math
import textwrap

import numpy as np
import pytest

from agora.robot_core.bresenham import line_cells
from agora.robot_core.cells import UNMAPPED, encode_cells, is_free, is_occupied
from agora.robot_core.local_map import LocalMap, MapGeometry
from agora.robot_core.planning.astar import astar, inflate, line_of_sight, smooth
from agora.robot_core.planning.route import (
    coarse_route,
    local_path,
    passable_cells,
    plan_local,
)

GEOMETRY = MapGeometry(env_cells=168)
FREE = int(encode_cells(False, 0.0, error_scale=40.0))
OCC = int(encode_cells(True, 0.0, error_scale=40.0))
RADIUS_M = 0.06


def parse(art: str) -> tuple[np.ndarray, dict[str, list[tuple[int, int]]]]:
    """ASCII art → (passable bool grid, {letter: [(ix, iy), ...]})."""
    rows = textwrap.dedent(art).strip("\n").splitlines()
    grid = np.array([[ch not in "#?" for ch in row] for row in rows], dtype=bool)
    marks: dict[str, list[tuple[int, int]]] = {}
    for iy, row in enumerate(rows):
        for ix, ch in enumerate(row):
            if ch.isalpha():
                marks.setdefault(ch, []).append((ix, iy))
    return grid, marks


def path_length(path) -> float:
    return sum(math.hypot(b[0] - a[0], b[1] - a[1]) for a, b in itertools.pairwise(path))


def assert_valid(path, passable) -> None:
    """Consecutive cells are neighbours, all passable, and no diagonal cuts a corner."""
    for (x0, y0), (x1, y1) in itertools.pairwise(path):
        assert max(abs(x1 - x0), abs(y1 - y0)) == 1
        assert passable[y1, x1]
        if x0 != x1 and y0 != y1:
            assert passable[y0, x1] and passable[y1, x0]


# ---------------------------------------------------------------- astar


def test_astar_finds_the_shortest_path_around_a_wall():
    grid, marks = parse("""
        ........
        ..#.....
        S.#...G.
        ..#.....
        ..#.....
    """)
    path = astar(grid, marks["S"][0], marks["G"][0])
    assert path is not None and path[0] == marks["S"][0] and path[-1] == marks["G"][0]
    assert_valid(path, grid)
    # The only way is over the wall's top through (2, 0), and diagonals may not cut
    # the wall's corner (2, 1): so straight steps into and out of the gap.
    over = [(0, 2), (1, 1), (1, 0), (2, 0), (3, 0), (4, 1), (5, 2), (6, 2)]
    assert path_length(path) == pytest.approx(path_length(over))
    assert all(not (x == 2 and y >= 1) for x, y in path)


def test_astar_returns_none_when_the_goal_is_enclosed():
    grid, marks = parse("""
        S.......
        ...###..
        ...#G#..
        ...###..
    """)
    assert astar(grid, marks["S"][0], marks["G"][0]) is None


def test_astar_does_not_squeeze_between_corner_touching_blocks():
    grid, marks = parse("""
        S#
        #G
    """)
    assert astar(grid, marks["S"][0], marks["G"][0]) is None
    assert astar(grid, marks["S"][0], marks["G"][0], diagonal=False) is None


def test_astar_is_deterministic_among_equal_paths():
    grid, marks = parse("""
        S.....
        ......
        ......
        .....G
    """)
    paths = [astar(grid.copy(), marks["S"][0], {marks["G"][0]}) for _ in range(5)]
    assert all(p == paths[0] for p in paths)
    # Many shortest paths exist (3 diagonals, 2 straights in any order); length is the octile one.
    assert path_length(paths[0]) == pytest.approx(2 + 3 * math.sqrt(2))


def test_astar_goes_to_the_nearest_of_several_goals():
    grid, marks = parse("""
        G.........
        ..........
        ....S.....
        ######.###
        .......G..
    """)
    # (0, 0) costs 2 + 2√2 ≈ 4.83; (7, 4), through the gap without cutting its corners, costs 5.
    path = astar(grid, marks["S"][0], set(marks["G"]))
    assert path is not None and path[-1] == (0, 0)
    assert path_length(path) == pytest.approx(2 + 2 * math.sqrt(2))
    assert path_length(astar(grid, marks["S"][0], (7, 4))) == pytest.approx(5.0)


def test_astar_four_connected_and_costs():
    grid, marks = parse("""
        S...
        ....
        ...G
    """)
    path4 = astar(grid, marks["S"][0], marks["G"][0], diagonal=False)
    assert path4 is not None and len(path4) == 6  # Manhattan 5 steps
    # Make the middle row expensive: the cheapest path hugs the top row and drops down at the end.
    cost = np.ones(grid.shape)
    cost[1, :3] = 50.0
    path = astar(grid, marks["S"][0], marks["G"][0], cost=cost)
    assert path is not None and all(cost[y, x] == 1.0 for x, y in path)
    with pytest.raises(ValueError):
        astar(grid, marks["S"][0], marks["G"][0], cost=np.zeros(grid.shape))


def test_astar_start_in_goals_and_unusable_goals():
    grid, _marks = parse("""
        S.#
    """)
    assert astar(grid, (0, 0), {(0, 0), (1, 0)}) == [(0, 0)]
    assert astar(grid, (0, 0), (2, 0)) is None  # the goal is a wall
    assert astar(grid, (0, 0), (9, 9)) is None  # outside
    with pytest.raises(ValueError):
        astar(grid, (5, 0), (1, 0))


# ---------------------------------------------------------------- inflate


def test_inflate_marks_a_disc_around_each_blocked_cell():
    blocked = np.zeros((9, 9), dtype=bool)
    blocked[4, 4] = True
    out = inflate(blocked, 2)
    yy, xx = np.mgrid[0:9, 0:9]
    assert np.array_equal(out, (xx - 4) ** 2 + (yy - 4) ** 2 <= 4)
    assert np.array_equal(inflate(blocked, 0), blocked)
    corner = np.zeros((5, 5), dtype=bool)
    corner[0, 0] = True
    assert inflate(corner, 1).sum() == 3  # the disc is clipped at the grid's edge


def test_a_gap_narrower_than_the_robot_is_not_passable():
    # A wall across the grid with a gap of 5 cells; the robot needs 2·3 + 1 = 7.
    walls, marks = parse("""
        ...............
        ...............
        ...............
        S..............
        ...............
        ...............
        #####.....#####
        ...............
        ...............
        ...............
        .......G.......
        ...............
    """)
    blocked = ~walls
    assert astar(walls, marks["S"][0], marks["G"][0]) is not None
    assert astar(~inflate(blocked, 3), marks["S"][0], marks["G"][0]) is None
    # Radius 2 needs 5 free cells: the gap just fits, and the path goes through its centre column.
    path = astar(~inflate(blocked, 2), marks["S"][0], marks["G"][0])
    assert path is not None and (7, 6) in path


# ---------------------------------------------------------------- smooth


def test_smooth_keeps_only_the_corner_waypoints():
    grid, marks = parse("""
        S.........
        ..........
        #######...
        ..........
        G.........
    """)
    path = astar(grid, marks["S"][0], marks["G"][0])
    short = smooth(path, grid)
    assert short[0] == marks["S"][0] and short[-1] == marks["G"][0]
    assert 3 <= len(short) < len(path)
    assert all(line_of_sight(grid, a, b) for a, b in itertools.pairwise(short))
    # Every waypoint but the ends sits by the wall's end, where the sight line breaks.
    assert all(x >= 6 and 1 <= y <= 3 for x, y in short[1:-1])
    assert smooth(path[:2], grid) == path[:2]


# ---------------------------------------------------------------- coarse_route


def test_coarse_route_goes_around_untraversable_local_maps():
    traversable, marks = parse("""
        S.#..
        ..#.G
        ..#..
        ..#..
        .....
    """)
    route = coarse_route(traversable, marks["S"][0], marks["G"][0])
    assert route is not None and route[0] == (0, 0) and route[-1] == (4, 1)
    assert all(traversable[j, i] for i, j in route)
    assert any(j == 4 for _, j in route)  # below the blocked column
    blocked = traversable.copy()
    blocked[4, 2] = False
    assert coarse_route(blocked, marks["S"][0], marks["G"][0]) is None
    with pytest.raises(ValueError):
        coarse_route(np.ones((2, 3), dtype=bool), (0, 0), (1, 1))


# ---------------------------------------------------------------- local_path

BLOCK = 6
"""Each character of a local-map drawing stands for BLOCK × BLOCK cells (0.12 m)."""


def local_map_from_art(art: str) -> LocalMap:
    """A 14×14-character drawing of the 84×84-cell local map (1, 1)."""
    rows = textwrap.dedent(art).strip("\n").splitlines()
    values = {".": FREE, "#": OCC, "?": UNMAPPED}
    chars = np.array([[values[ch] for ch in row] for row in rows], dtype=np.uint8)
    assert chars.shape == (84 // BLOCK, 84 // BLOCK)
    grid = np.kron(chars, np.ones((BLOCK, BLOCK), dtype=np.uint8))
    return LocalMap.from_base(GEOMETRY, (1, 1), grid)


def char_centre_m(col: int, row: int) -> tuple[float, float]:
    """World position of the centre of drawing character (col, row)."""
    origin = 28 * GEOMETRY.cell_m
    side = BLOCK * GEOMETRY.cell_m
    return (origin + (col + 0.5) * side, origin + (row + 0.5) * side)


def segment_cells(local: LocalMap, a_m, b_m) -> np.ndarray:
    ix0, iy0 = GEOMETRY.origin_cells(local.index)
    ax, ay = GEOMETRY.cell_of(*a_m)
    bx, by = GEOMETRY.cell_of(*b_m)
    return line_cells(ax - ix0, ay - iy0, bx - ix0, by - iy0)


UNMAPPED_POCKET = """
    ..............
    ..............
    ..............
    ....??????....
    ....??????....
    ....??????....
    ....??????....
    ....??????....
    ....??????....
    ....######....
    ..............
    ..............
    ..............
    ..............
"""


def test_local_path_never_crosses_unmapped_or_occupied_cells():
    local = local_map_from_art(UNMAPPED_POCKET)
    start, goal = char_centre_m(6, 12), char_centre_m(7, 1)
    path = local_path(local, start, goal, radius_m=RADIUS_M)
    assert path is not None and math.dist(path[-1], goal) < 0.05
    near_wall = inflate(is_occupied(local.grid), 3)  # the body radius, 0.06 m, in cells
    for a, b in itertools.pairwise([start, *path]):
        cells = segment_cells(local, a, b)
        assert is_free(local.grid[cells[:, 1], cells[:, 0]]).all()
        assert not near_wall[cells[:, 1], cells[:, 0]].any()
    assert passable_cells(local, radius_m=RADIUS_M).sum() < is_free(local.grid).sum()
    assert local_path(local, start, goal, radius_m=RADIUS_M) == path  # deterministic


def test_local_path_heads_for_the_closest_reachable_free_cell_to_an_outside_goal():
    local = local_map_from_art("""
        ??????????????
        ??????????????
        ??????????????
        ??????????????
        ???.......????
        ???.......????
        ???.......????
        ???.......????
        ???.......????
        ???.......????
        ??????????????
        ??????????????
        ??????????????
        ??????????????
    """)
    start = char_centre_m(4, 7)
    outside = (char_centre_m(13, 7)[0] + 1.0, char_centre_m(13, 7)[1])  # a metre east of the map
    plan = plan_local(local, start, outside, radius_m=RADIUS_M)
    assert plan.waypoints_m is not None and plan.waypoints_m[-1] == plan.best_m
    # The known free block ends at column 9, i.e. x of its east edge; the robot keeps to free cells.
    east_edge_m = char_centre_m(9, 7)[0] + 0.5 * BLOCK * GEOMETRY.cell_m
    assert east_edge_m - 0.03 < plan.best_m[0] < east_edge_m
    assert abs(plan.best_m[1] - outside[1]) < 0.03
    # From there nothing closer is reachable.
    assert local_path(local, plan.best_m, outside, radius_m=RADIUS_M) is None


def test_a_robot_that_came_within_the_clearance_of_an_obstacle_can_still_plan_its_way_off_it():
    # Another robot's keep-off disc, or a wall, 3 cm from the robot's centre: nearer than its body radius
    # plus the clearance the planner keeps, so the cells around it are not passable.
    local = local_map_from_art("\n".join(["." * 7 + "#" + "." * 6] * 14))
    wall_west_m = char_centre_m(7, 7)[0] - 0.5 * BLOCK * GEOMETRY.cell_m
    start = (wall_west_m - 0.03, char_centre_m(7, 7)[1])
    away = (start[0] - 0.5, start[1])
    plan = plan_local(local, start, away, radius_m=RADIUS_M)
    assert plan.waypoints_m is not None and plan.best_distance_m < 0.05
    assert all(x < wall_west_m - RADIUS_M for x, _ in plan.waypoints_m[1:])  # off it, then clear of it


def test_local_path_is_none_when_nothing_free_is_reachable():
    local = LocalMap.from_base(GEOMETRY, (1, 1), np.full((84, 84), UNMAPPED, dtype=np.uint8))
    centre = char_centre_m(7, 7)
    assert local_path(local, centre, (centre[0] + 0.5, centre[1]), radius_m=RADIUS_M) is None
    with pytest.raises(ValueError):
        local_path(local, (0.0, 0.0), centre, radius_m=RADIUS_M)
