"""Grid A*, obstacle inflation and string-pulling (FOLLOW_PATH, 4.2.4–4.3, fig. 4.26).

FOLLOW_PATH takes a robot over longer distances than one view plan: across its
local map around obstacles, and from local map to local map (WIDE_AREA_EXPLORATION).
Both are shortest-path searches on a grid, done here with A* [Hart, Nilsson and
Raphael 1968] over 8-connected cells with the octile-distance heuristic.

Conventions: grids are indexed ``[iy, ix]``; cells are ``(ix, iy)`` tuples.
A diagonal step is allowed only when both orthogonal cells it passes are
passable (no cutting of corners), so a path never squeezes between two blocked
cells that touch at a corner. Ties are broken on (f, h, iy, ix), so the same
input always gives the same path.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Iterable, Sequence
from functools import lru_cache

import numpy as np

from agora.robot_core.bresenham import line_cells  # unchanged by the speed-ups: no copy needed

Cell = tuple[int, int]

SQRT2 = math.sqrt(2.0)
_GOAL_CHUNK = 256
"""Goals per vectorised heuristic pass (bounds the temporary array to cells × 256)."""


def _goal_cells(goals: Cell | Iterable[Cell]) -> list[Cell]:
    if isinstance(goals, tuple) and len(goals) == 2 and all(isinstance(v, (int, np.integer)) for v in goals):
        return [(int(goals[0]), int(goals[1]))]
    return sorted({(int(g[0]), int(g[1])) for g in goals})


def _heuristic(shape: tuple[int, int], goals: list[Cell], *, diagonal: bool) -> np.ndarray:
    """Distance [steps] from every cell to the nearest goal: octile if diagonal, else Manhattan."""
    height, width = shape
    yy, xx = np.mgrid[0:height, 0:width]
    best = np.full(shape, np.inf)
    targets = np.asarray(goals, dtype=np.int64)
    for start in range(0, len(targets), _GOAL_CHUNK):
        chunk = targets[start:start + _GOAL_CHUNK]
        dx = np.abs(xx[..., None] - chunk[:, 0])
        dy = np.abs(yy[..., None] - chunk[:, 1])
        if diagonal:
            h = np.maximum(dx, dy) + (SQRT2 - 1.0) * np.minimum(dx, dy)
        else:
            h = (dx + dy).astype(np.float64)
        best = np.minimum(best, h.min(axis=-1))
    return best


def astar(passable: np.ndarray, start: Cell, goals: Cell | Iterable[Cell], *, diagonal: bool = True,
          cost: np.ndarray | None = None) -> list[Cell] | None:
    """The cheapest path of cells from start to the nearest reachable goal, or None.

    passable: bool grid ``[iy, ix]``, True where the path may go.
    start: ``(ix, iy)``; the search starts there whether or not it is passable
        (it is where the robot is).
    goals: one ``(ix, iy)`` or a set of them; goals outside the grid or not
        passable are ignored. The path ends at whichever goal is cheapest to reach.
    diagonal: 8-connected (steps of length 1 and √2) if True, else 4-connected.
    cost: optional float grid ``[iy, ix]`` of per-cell cost factors (> 0, default 1):
        a step costs its length times the factor of the cell it enters.

    Returns the cells from start to the goal, both included, or None if no goal
    can be reached.
    """
    grid = np.asarray(passable, dtype=bool)
    if grid.ndim != 2:
        raise ValueError(f"passable must be 2-D, got shape {grid.shape}")
    height, width = grid.shape
    sx, sy = int(start[0]), int(start[1])
    if not (0 <= sx < width and 0 <= sy < height):
        raise ValueError(f"start {start} outside the {width}x{height} grid")
    targets = [(gx, gy) for gx, gy in _goal_cells(goals)
               if 0 <= gx < width and 0 <= gy < height and (grid[gy, gx] or (gx, gy) == (sx, sy))]
    if (sx, sy) in targets:
        return [(sx, sy)]
    if not targets:
        return None
    if cost is None:
        factor = None
        scale = 1.0
    else:
        factor_grid = np.asarray(cost, dtype=np.float64)
        if factor_grid.shape != grid.shape:
            raise ValueError(f"cost has shape {factor_grid.shape}, passable {grid.shape}")
        if not np.all(np.isfinite(factor_grid)) or np.any(factor_grid <= 0.0):
            raise ValueError("cost factors must be finite and > 0")
        factor = factor_grid.ravel().tolist()
        scale = float(factor_grid[grid].min()) if grid.any() else 1.0
    # Scaling by the smallest factor keeps the heuristic admissible for any cost grid.
    h_grid = (_heuristic(grid.shape, targets, diagonal=diagonal) * scale).ravel().tolist()

    open_cells = grid.ravel().tolist()
    start_index = sy * width + sx
    open_cells[start_index] = True
    goal_set = {gy * width + gx for gx, gy in targets}
    orthogonal = ((1, 0), (0, 1), (-1, 0), (0, -1))
    diagonals = ((1, 1), (-1, 1), (-1, -1), (1, -1)) if diagonal else ()
    g = [math.inf] * (width * height)
    parent = [-1] * (width * height)
    closed = bytearray(width * height)
    g[start_index] = 0.0
    heap = [(h_grid[start_index], h_grid[start_index], sy, sx)]
    while heap:
        _, _, y, x = heapq.heappop(heap)
        index = y * width + x
        if closed[index]:
            continue
        closed[index] = 1
        if index in goal_set:
            path = []
            while index >= 0:
                path.append((index % width, index // width))
                index = parent[index]
            return path[::-1]
        base = g[index]
        for steps, length in ((orthogonal, 1.0), (diagonals, SQRT2)):
            for dx, dy in steps:
                nx, ny = x + dx, y + dy
                if not (0 <= nx < width and 0 <= ny < height):
                    continue
                n_index = ny * width + nx
                if not open_cells[n_index] or closed[n_index]:
                    continue
                if dx and dy and not (open_cells[y * width + nx] and open_cells[ny * width + x]):
                    continue  # no corner cutting
                step = length if factor is None else length * factor[n_index]
                candidate = base + step
                if candidate < g[n_index]:
                    g[n_index] = candidate
                    parent[n_index] = index
                    h = h_grid[n_index]
                    heapq.heappush(heap, (candidate + h, h, ny, nx))
    return None


@lru_cache(maxsize=16)
def _disc(radius_cells: int) -> tuple[tuple[int, int], ...]:
    span = range(-radius_cells, radius_cells + 1)
    return tuple((dx, dy) for dy in span for dx in span if dx * dx + dy * dy <= radius_cells * radius_cells)


def inflate(blocked: np.ndarray, radius_cells: int) -> np.ndarray:
    """Cells within ``radius_cells`` (Euclidean, a disc) of a blocked cell.

    blocked: bool grid ``[iy, ix]``. Cells outside the grid count as not blocked;
    pad the grid first to treat the border as a wall.
    The disc is the one planning.clearance checks a move against, so a cell not
    in the result is one where the robot's body touches no blocked cell.
    """
    cells = np.asarray(blocked, dtype=bool)
    if radius_cells < 0:
        raise ValueError(f"radius_cells must be >= 0, got {radius_cells}")
    if radius_cells == 0:
        return cells.copy()
    r = int(radius_cells)
    height, width = cells.shape
    padded = np.pad(cells, r, constant_values=False)
    out = np.zeros_like(cells)
    for dx, dy in _disc(r):
        out |= padded[r + dy:r + dy + height, r + dx:r + dx + width]
    return out


def line_of_sight(passable: np.ndarray, a: Cell, b: Cell) -> bool:
    """True if every cell of the Bresenham line a→b is passable, without cutting corners."""
    grid = np.asarray(passable, dtype=bool)
    line = line_cells(a[0], a[1], b[0], b[1])
    height, width = grid.shape
    ix, iy = line[:, 0], line[:, 1]
    if np.any((ix < 0) | (ix >= width) | (iy < 0) | (iy >= height)):
        return False
    if not grid[iy, ix].all():
        return False
    step = np.diff(line, axis=0)
    corner = (step[:, 0] != 0) & (step[:, 1] != 0)
    if corner.any():
        # A diagonal step passes two orthogonal cells; both must be passable (as in astar).
        x0, y0 = ix[:-1][corner], iy[:-1][corner]
        x1, y1 = ix[1:][corner], iy[1:][corner]
        if not (grid[y0, x1].all() and grid[y1, x0].all()):
            return False
    return True


def smooth(path: Sequence[Cell], passable: np.ndarray) -> list[Cell]:
    """String-pulling: keep a waypoint only where the line of sight from the last kept one breaks.

    path: cells from start to goal (as astar returns them). The first and last
    cells are always kept; every straight segment between kept cells is a
    Bresenham line of passable cells.
    """
    cells = [(int(x), int(y)) for x, y in path]
    if len(cells) <= 2:
        return cells
    kept = [cells[0]]
    for i in range(1, len(cells) - 1):
        if not line_of_sight(passable, kept[-1], cells[i + 1]):
            kept.append(cells[i])
    kept.append(cells[-1])
    return kept
