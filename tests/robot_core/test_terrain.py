"""Routes over known terrain (robot_core.planning.terrain): walls close them, doors and known ground open them."""

from __future__ import annotations

from itertools import pairwise

import numpy as np
import pytest

from agora.robot_core.cells import UNDETERMINED, UNMAPPED, encode_cells
from agora.robot_core.planning.terrain import (
    TERRAIN_CELLS,
    UNREACHED,
    distances_from,
    frontier,
    known_free_terrain,
    nearest_to,
    path_to,
    terrain_cell,
    unseen_terrain,
    viewing_cell,
    waypoints_to,
)

FREE = int(encode_cells(False, 0.0, error_scale=40.0))
WALL = int(encode_cells(True, 0.0, error_scale=40.0))
CELL_M = 0.02
T = TERRAIN_CELLS


def room_with_wall(*, door: bool) -> np.ndarray:
    """20 x 20 terrain cells of free map, a wall down the middle (x = 10), a door near the bottom if asked."""
    grid = np.full((20 * T, 20 * T), FREE, dtype=np.uint8)
    grid[:, 10 * T + 2:10 * T + 4] = WALL
    if door:
        grid[16 * T:19 * T, 10 * T:11 * T] = FREE
    return grid


def test_a_wall_closes_the_terrain_cells_it_runs_through_and_a_door_opens_them():
    closed = known_free_terrain(room_with_wall(door=False))
    assert closed.shape == (20, 20)
    assert not closed[:, 10].any() and closed[:, 9].all() and closed[:, 11].all()
    opened = known_free_terrain(room_with_wall(door=True))
    assert opened[16:19, 10].all() and not opened[:16, 10].any()


def test_unmapped_undetermined_and_half_known_cells():
    grid = np.full((4 * T, 4 * T), UNMAPPED, dtype=np.uint8)
    grid[:, :T] = FREE                          # column 0: all free
    grid[:, T:T + T // 2 + 1] = FREE            # column 1: just over half free, the rest unmapped
    grid[:, 2 * T:2 * T + T // 2 - 1] = FREE    # column 2: under half
    grid[:, 3 * T:] = FREE
    grid[T + 3, 3 * T + 3] = UNDETERMINED       # column 3: one undetermined cell closes row 1
    terrain = known_free_terrain(grid)
    assert terrain[:, 0].all() and terrain[:, 1].all() and not terrain[:, 2].any()
    assert not terrain[1, 3] and terrain[0, 3] and terrain[2:, 3].all()


def test_unseen_ground_is_mostly_unmapped_with_nothing_occupied_or_undetermined_in_it():
    grid = np.full((3 * T, 4 * T), UNMAPPED, dtype=np.uint8)
    grid[:, :T] = FREE                          # column 0: seen
    grid[:, T:T + T // 2] = FREE                # column 1: under half free, the rest unmapped
    grid[0, 2 * T] = WALL                       # column 2: a wall cell in row 0
    grid[2 * T + 1, 3 * T + 1] = UNDETERMINED   # column 3: an undetermined cell in row 2
    unseen = unseen_terrain(grid)
    assert unseen.shape == (3, 4)
    assert not unseen[:, 0].any() and unseen[:, 1].all()
    assert not unseen[0, 2] and unseen[1:, 2].all()
    assert unseen[:2, 3].all() and not unseen[2, 3]


def test_the_frontier_is_reached_ground_next_to_unseen_ground_and_not_across_a_wall():
    grid = room_with_wall(door=False)
    grid[:, 16 * T:] = UNMAPPED    # the far room's east part is unseen
    grid[:10 * T, 3 * T:4 * T] = UNMAPPED  # and a strip in the robot's own room, rows 0-9 of column 3
    distance = distances_from(known_free_terrain(grid), (1, 1))
    edge = frontier(distance, unseen_terrain(grid))
    assert edge[:11, 2].all() and edge[:11, 4].all() and edge[10, 3], "round the strip"
    assert edge.sum() == 2 * 11 + 1, "nothing more: the far room's unseen ground is beyond the wall"
    beyond = distances_from(known_free_terrain(grid), (12, 1))
    assert frontier(beyond, unseen_terrain(grid))[:, 15].all(), "from the far room, its own edge"


def test_through_a_wall_there_is_no_way_and_with_a_door_the_way_goes_round_through_it():
    start, goal = (5, 5), (15, 5)
    closed = distances_from(known_free_terrain(room_with_wall(door=False)), start)
    assert closed[goal[1], goal[0]] == UNREACHED and closed[5, 9] == 4
    opened = distances_from(known_free_terrain(room_with_wall(door=True)), start)
    assert opened[goal[1], goal[0]] > 10, "the straight way is 10 steps; the door is 11 rows down"
    path = path_to(opened, goal)
    assert path[0] == start and path[-1] == goal
    assert any(x == 10 and 16 <= y < 19 for x, y in path), "through the door"
    assert all(max(abs(a[0] - b[0]), abs(a[1] - b[1])) == 1 for a, b in pairwise(path))


def test_no_diagonal_slips_through_a_wall_drawn_with_a_corner_gap():
    passable = np.ones((6, 6), dtype=bool)
    for k in range(6):  # a diagonal wall from the top-left to the bottom-right corner
        passable[k, k] = False
    distance = distances_from(passable, (0, 5))
    assert distance[0, 5] == UNREACHED and distance[5, 0] == 0 and distance[4, 0] == 1


def test_the_robots_own_cell_counts_as_passable():
    passable = np.ones((3, 3), dtype=bool)
    passable[1, 1] = False
    assert distances_from(passable, (1, 1))[0, 1] == 1


def test_waypoints_are_the_corners_of_the_way_and_its_end():
    terrain = known_free_terrain(room_with_wall(door=True))
    start = terrain_cell(5.5 * T * CELL_M, 5.5 * T * CELL_M, cell_m=CELL_M, shape=terrain.shape)
    distance = distances_from(terrain, start)
    goal = (15, 5)
    way = waypoints_to(distance, goal, cell_m=CELL_M)
    side = T * CELL_M
    assert way[-1] == pytest.approx(((goal[0] + 0.5) * side, (goal[1] + 0.5) * side))
    assert 2 <= len(way) <= 6, "a corner before the door and one after it, about"
    assert any(9 * side <= x <= 12 * side and y >= 15 * side for x, y in way[:-1]), "by the door"


def test_the_nearest_reached_cell_to_a_point():
    distance = distances_from(known_free_terrain(room_with_wall(door=False)), (2, 2))
    everywhere = np.ones(distance.shape, dtype=bool)
    assert nearest_to(distance, everywhere, (15.5, 5.5)) == (9, 5), "the wall's near side"
    beyond = np.zeros(distance.shape, dtype=bool)
    beyond[:, 11:] = True
    assert nearest_to(distance, beyond, (15.5, 5.5)) is None


def test_the_place_to_view_a_point_from_is_on_its_side_of_the_wall():
    # The target stands just west of the wall, the robot just east of it: through the wall it is
    # within camera range, but in view only from the west side, by way of the door.
    side = T * CELL_M
    target = (9.5 * side, 8.5 * side)
    view = dict(near_m=0.22, far_m=0.44, cell_m=CELL_M)
    terrain = known_free_terrain(room_with_wall(door=True))
    distance = distances_from(terrain, (11, 8))
    cell = viewing_cell(terrain, distance, target, **view)
    assert cell is not None and cell[0] < 10, "on the target's side"
    gap = np.hypot((cell[0] + 0.5) * side - target[0], (cell[1] + 0.5) * side - target[1])
    assert 0.22 <= gap <= 0.44
    assert cell[1] > 8, "the nearest such place by the way through the door, which is below"
    # Without the door, no reached place has the target in view.
    closed = known_free_terrain(room_with_wall(door=False))
    assert viewing_cell(closed, distances_from(closed, (11, 8)), target, **view) is None
    # On the target's side, the place is the one fewest steps away: where the robot stands, if it can.
    assert viewing_cell(closed, distances_from(closed, (6, 8)), target, **view) == (6, 8)
    assert viewing_cell(closed, distances_from(closed, (2, 8)), target, **view) == (6, 8)
