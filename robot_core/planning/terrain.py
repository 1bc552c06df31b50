"""Routes over the shared map's known free ground, at a coarse scale (4.2.5, 2.2.4).

The wide-area grid says how much of each local map is mapped and occupied, not
where its walls are: two rooms on either side of a wall share local maps that
are mapped and mostly free, so a route over local maps goes through the wall.
The Map Aggregator therefore also publishes its map as terrain cells of
TERRAIN_CELLS map cells a side (0.14 m), each passable when at least half of it
is mapped free and none of it is occupied or undetermined. A door (at least 0.4
m on the generated floors) stays at least two terrain cells wide; a wall closes the
terrain cells it runs through. Routes follow only the ground robots have
mapped, as a robot drives only over terrain it knows (2.2.4). It also publishes
the terrain cells nobody has seen yet (mostly unmapped, nothing occupied): a
wide-area target is reached ground next to them (``frontier``), so a local map
whose unknown part lies beyond a wall is no target.

``distances_from`` floods the terrain from the robot once;
a target's route is then a look-up, and only the chosen target's path is
traced back (``path_to``) and pulled straight into waypoints.
"""

from __future__ import annotations

import numpy as np

from agora.robot_core.bresenham import line_cells
from agora.robot_core.cells import UNDETERMINED, UNMAPPED, is_free, is_occupied
from agora.robot_core.planning.astar import Cell, smooth

TERRAIN_CELLS = 7
"""Side of a terrain cell [map cells]."""
MIN_FREE_SHARE = 0.5
"""A terrain cell is passable when at least this share of its map cells is mapped free (and none is occupied)."""
MIN_UNSEEN_SHARE = 0.5
"""A terrain cell is unseen ground when at least this share of its map cells is unmapped (and none is occupied
or undetermined): what is left to explore there."""
UNREACHED = -1


def _blocks(grid: np.ndarray, cells: int) -> np.ndarray:
    """The map as ``[ty, y, tx, x]`` blocks of terrain cells (the edge rows that do not fill one left out)."""
    if cells < 1:
        raise ValueError(f"cells must be >= 1, got {cells}")
    n_y, n_x = grid.shape[0] // cells, grid.shape[1] // cells
    return np.asarray(grid)[:n_y * cells, :n_x * cells].reshape(n_y, cells, n_x, cells)


def _closed(blocks: np.ndarray) -> np.ndarray:
    """Terrain cells with a map cell occupied or undetermined in them."""
    return np.asarray((is_occupied(blocks) | (blocks == UNDETERMINED)).any(axis=(1, 3)))


def known_free_terrain(grid: np.ndarray, *, cells: int = TERRAIN_CELLS) -> np.ndarray:
    """Bool grid ``[ty, tx]`` of passable terrain cells of a map of agora cells (the edge rows that do not fill a
    whole terrain cell are left out)."""
    blocks = _blocks(grid, cells)
    return np.asarray((is_free(blocks).mean(axis=(1, 3)) >= MIN_FREE_SHARE) & ~_closed(blocks))


def unseen_terrain(grid: np.ndarray, *, cells: int = TERRAIN_CELLS) -> np.ndarray:
    """Bool grid ``[ty, tx]`` of terrain cells nobody has seen yet: mostly unmapped, nothing occupied in them."""
    blocks = _blocks(grid, cells)
    return np.asarray(((blocks == UNMAPPED).mean(axis=(1, 3)) >= MIN_UNSEEN_SHARE) & ~_closed(blocks))


def terrain_cell(x_m: float, y_m: float, *, cell_m: float, shape: tuple[int, int],
                 cells: int = TERRAIN_CELLS) -> Cell:
    """The terrain cell ``(tx, ty)`` holding a point, clamped to the grid."""
    side = cells * cell_m
    return (min(max(int(x_m // side), 0), shape[1] - 1), min(max(int(y_m // side), 0), shape[0] - 1))


def terrain_centre(cell: Cell, *, cell_m: float, cells: int = TERRAIN_CELLS) -> tuple[float, float]:
    """The centre of terrain cell ``(tx, ty)`` [m]."""
    side = cells * cell_m
    return ((cell[0] + 0.5) * side, (cell[1] + 0.5) * side)


def _shift(a: np.ndarray, dx: int, dy: int) -> np.ndarray:
    """``b[y, x] = a[y - dy, x - dx]``, False beyond the edge."""
    b = np.zeros_like(a)
    height, width = a.shape
    b[max(dy, 0):height + min(dy, 0), max(dx, 0):width + min(dx, 0)] = \
        a[max(-dy, 0):height + min(-dy, 0), max(-dx, 0):width + min(-dx, 0)]
    return b


ORTHOGONAL = ((1, 0), (0, 1), (-1, 0), (0, -1))
DIAGONAL = ((1, 1), (-1, 1), (-1, -1), (1, -1))


def distances_from(passable: np.ndarray, start: Cell) -> np.ndarray:
    """Steps from start to every cell over passable cells; UNREACHED where there is no way.

    8-connected, a diagonal step counting as one (as routes over local maps count them), and only where both
    cells beside it are passable: a route never slips through a wall that the map draws with a corner gap.
    The start counts as passable: it is where the robot stands, which the map may show occupied (its own
    body, a neighbour's) or not yet mapped free.
    """
    free = np.asarray(passable, dtype=bool).copy()
    free[start[1], start[0]] = True
    height, width = free.shape

    def shifted(padded: np.ndarray, dx: int, dy: int) -> np.ndarray:
        # _shift as a view of a copy padded with one False cell on every side: b[y, x] = a[y - dy, x - dx].
        return padded[1 - dy:1 - dy + height, 1 - dx:1 - dx + width]

    free_padded = np.pad(free, 1)
    beside = [(dx, dy, shifted(free_padded, dx, 0) & shifted(free_padded, 0, dy)) for dx, dy in DIAGONAL]
    distance = np.full(free.shape, UNREACHED, dtype=np.int32)
    distance[start[1], start[0]] = 0
    front_padded = np.zeros((height + 2, width + 2), dtype=bool)
    front_padded[start[1] + 1, start[0] + 1] = True
    todo = free.copy()  # free and not yet reached
    todo[start[1], start[0]] = False
    grown = np.empty_like(free)
    corner = np.empty_like(free)
    step = 0
    while True:
        step += 1
        np.logical_or(shifted(front_padded, 1, 0), shifted(front_padded, -1, 0), out=grown)
        grown |= shifted(front_padded, 0, 1)
        grown |= shifted(front_padded, 0, -1)
        for dx, dy, ok in beside:
            np.logical_and(shifted(front_padded, dx, dy), ok, out=corner)
            grown |= corner
        grown &= todo
        if not grown.any():
            return distance
        distance[grown] = step
        todo &= ~grown
        front_padded[1:-1, 1:-1] = grown


def frontier(distance: np.ndarray, unseen: np.ndarray) -> np.ndarray:
    """Reached terrain cells next to unseen ground (8 neighbours): where a robot can drive to see more."""
    beside = np.zeros_like(unseen, dtype=bool)
    for dx, dy in (*ORTHOGONAL, *DIAGONAL):
        beside |= _shift(np.asarray(unseen, dtype=bool), dx, dy)
    return np.asarray(beside & (distance >= 0))


def nearest_to(distance: np.ndarray, mask: np.ndarray, point: tuple[float, float]) -> Cell | None:
    """The reached cell of ``mask`` whose centre is nearest ``point`` (in terrain cells; ties: lowest ty, then
    tx), or None."""
    rows, cols = np.nonzero(mask & (distance >= 0))
    if rows.size == 0:
        return None
    gap = np.hypot(cols + 0.5 - point[0], rows + 0.5 - point[1])
    best = int(np.argmin(gap))
    return (int(cols[best]), int(rows[best]))


def viewing_cell(passable: np.ndarray, distance: np.ndarray, target_m: tuple[float, float], *, near_m: float,
                 far_m: float, cell_m: float, cells: int = TERRAIN_CELLS) -> Cell | None:
    """The reached terrain cell fewest steps away from which ``target_m`` is in a camera's view: its centre
    between ``near_m`` and ``far_m`` of the target, with passable terrain on the line to the target's cell (a
    wall between would hide it). Ties: nearest the target, then lowest ty, then tx. None if there is none."""
    side = cells * cell_m
    target = terrain_cell(*target_m, cell_m=cell_m, shape=distance.shape, cells=cells)
    rows, cols = np.nonzero(distance >= 0)
    gap = np.hypot((cols + 0.5) * side - target_m[0], (rows + 0.5) * side - target_m[1])
    usable = (gap >= near_m) & (gap <= far_m)
    for k in sorted(np.flatnonzero(usable), key=lambda k: (distance[rows[k], cols[k]], gap[k], rows[k], cols[k])):
        line = line_cells(int(cols[k]), int(rows[k]), target[0], target[1])[1:-1]
        if passable[line[:, 1], line[:, 0]].all():
            return (int(cols[k]), int(rows[k]))
    return None


def path_to(distance: np.ndarray, goal: Cell) -> list[Cell]:
    """Cells from the start to a reached ``goal``, both included, stepping down the distances."""
    if distance[goal[1], goal[0]] < 0:
        raise ValueError(f"terrain cell {goal} is not reached")
    reached = distance >= 0
    height, width = distance.shape
    path = [goal]
    x, y = goal
    while distance[y, x] > 0:
        d = distance[y, x]
        for dx, dy in (*ORTHOGONAL, *DIAGONAL):
            nx, ny = x + dx, y + dy
            if not (0 <= nx < width and 0 <= ny < height) or distance[ny, nx] != d - 1:
                continue
            if dx and dy and not (reached[y, nx] and reached[ny, x]):
                continue
            x, y = nx, ny
            break
        path.append((x, y))
    return path[::-1]


def waypoints_to(distance: np.ndarray, goal: Cell, *, cell_m: float,
                 cells: int = TERRAIN_CELLS) -> list[tuple[float, float]]:
    """The path to ``goal`` pulled straight over the reached terrain: its corners and its end [m], start left out."""
    corners = smooth(path_to(distance, goal), distance >= 0)
    return [terrain_centre(c, cell_m=cell_m, cells=cells) for c in corners[1:]]
