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
from typing import cast

import numpy as np

Cell = tuple[int, int]

SQRT2 = math.sqrt(2.0)
_GOAL_CHUNK = 256
"""Goals per vectorised heuristic pass (bounds the temporary array to cells × 256)."""


def _goal_cells(goals: Cell | Iterable[Cell]) -> list[Cell]:
    if isinstance(goals, tuple) and len(goals) == 2 and all(isinstance(v, (int, np.integer)) for v in goals):
        one = cast(Cell, goals)
        return [(int(one[0]), int(one[1]))]
    many = cast("Iterable[Cell]", goals)
    return sorted({(int(g[0]), int(g[1])) for g in many})


@lru_cache(maxsize=8)
def _index_grids(shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """np.mgrid over the shape, built once per shape (it was a third of a local plan's time)."""
    yy, xx = np.mgrid[0:shape[0], 0:shape[1]]
    yy.setflags(write=False)
    xx.setflags(write=False)
    return yy, xx


def _heuristic(shape: tuple[int, int], goals: list[Cell], *, diagonal: bool) -> np.ndarray:
    """Distance [steps] from every cell to the nearest goal: octile if diagonal, else Manhattan."""
    yy, xx = _index_grids((int(shape[0]), int(shape[1])))
    if len(goals) == 1:
        # The chunked pass below with a single goal, without the goal axis: the same values.
        dx = np.abs(xx - goals[0][0])
        dy = np.abs(yy - goals[0][1])
        if diagonal:
            return np.asarray(np.maximum(dx, dy) + (SQRT2 - 1.0) * np.minimum(dx, dy))
        return np.asarray((dx + dy).astype(np.float64))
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
    factor, scale = _cost_factors(cost, grid)
    # Scaling by the smallest factor keeps the heuristic admissible for any cost grid.
    h_grid = (_heuristic(grid.shape, targets, diagonal=diagonal) * scale).ravel().tolist()
    open_cells = grid.ravel().tolist()
    open_cells[sy * width + sx] = True
    search = _Search(width, height, open_cells, h_grid, factor, diagonal=diagonal)
    return search.run((sx, sy), {gy * width + gx for gx, gy in targets})


def _cost_factors(cost: np.ndarray | None, grid: np.ndarray) -> tuple[list[float] | None, float]:
    """(per-cell factors as a flat list, or None for 1 everywhere; the smallest factor of a passable cell)."""
    if cost is None:
        return None, 1.0
    factor_grid = np.asarray(cost, dtype=np.float64)
    if factor_grid.shape != grid.shape:
        raise ValueError(f"cost has shape {factor_grid.shape}, passable {grid.shape}")
    if not np.all(np.isfinite(factor_grid)) or np.any(factor_grid <= 0.0):
        raise ValueError("cost factors must be finite and > 0")
    return factor_grid.ravel().tolist(), float(factor_grid[grid].min()) if grid.any() else 1.0


_ORTHOGONAL = ((1, 0), (0, 1), (-1, 0), (0, -1))
_DIAGONAL = ((1, 1), (-1, 1), (-1, -1), (1, -1))


class _Search:
    """One A* search over flat lists (ties broken on (f, h, iy, ix))."""

    def __init__(self, width: int, height: int, open_cells: list[bool], h_grid: list[float],
                 factor: list[float] | None, *, diagonal: bool) -> None:
        self.width, self.height, self.open_cells, self.h_grid, self.factor = width, height, open_cells, h_grid, factor
        self.moves = ((_ORTHOGONAL, 1.0), (_DIAGONAL if diagonal else (), SQRT2))
        self.g = [math.inf] * (width * height)
        self.parent = [-1] * (width * height)
        self.closed = bytearray(width * height)
        self.heap: list[tuple[float, float, int, int]] = []

    def run(self, start: Cell, goal_set: set[int]) -> list[Cell] | None:
        sx, sy = start
        width = self.width
        start_index = sy * width + sx
        self.g[start_index] = 0.0
        heap, closed = self.heap, self.closed
        heap.append((self.h_grid[start_index], self.h_grid[start_index], sy, sx))
        while heap:
            _, _, y, x = heapq.heappop(heap)
            index = y * width + x
            if closed[index]:
                continue
            closed[index] = 1
            if index in goal_set:
                return self._path(index)
            self._expand(x, y, index)
        return None

    def _path(self, index: int) -> list[Cell]:
        path = []
        while index >= 0:
            path.append((index % self.width, index // self.width))
            index = self.parent[index]
        return path[::-1]

    def _expand(self, x: int, y: int, index: int) -> None:
        width, height, open_cells, closed = self.width, self.height, self.open_cells, self.closed
        g, factor = self.g, self.factor
        base = g[index]
        for steps, length in self.moves:
            for dx, dy in steps:
                nx, ny = x + dx, y + dy
                if not (0 <= nx < width and 0 <= ny < height):
                    continue
                n_index = ny * width + nx
                if not open_cells[n_index] or closed[n_index]:
                    continue
                if dx and dy and not (open_cells[y * width + nx] and open_cells[ny * width + x]):
                    continue  # no corner cutting
                candidate = base + (length if factor is None else length * factor[n_index])
                if candidate < g[n_index]:
                    g[n_index] = candidate
                    self.parent[n_index] = index
                    h = self.h_grid[n_index]
                    heapq.heappush(self.heap, (candidate + h, h, ny, nx))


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
    # The disc is a stack of horizontal segments, |dx| <= w(dy): OR the grid shifted along the rows once per
    # half-width, then each row of the disc's segment of its width (4r + 1 shifts instead of one per disc cell).
    r = int(radius_cells)
    height, width = cells.shape
    padded = np.pad(cells, r, constant_values=False)
    along = [padded[:, r:r + width].copy()]
    for w in range(1, r + 1):
        wider = along[-1] | padded[:, r - w:r - w + width]
        wider |= padded[:, r + w:r + w + width]
        along.append(wider)
    out = np.zeros_like(cells)
    for dy, w in half_widths(r):
        out |= along[w][r + dy:r + dy + height]
    return out


@lru_cache(maxsize=16)
def half_widths(radius_cells: int) -> tuple[tuple[int, int], ...]:
    """(dy, largest |dx|) of each row of the disc."""
    widths: dict[int, int] = {}
    for dx, dy in _disc(radius_cells):
        widths[dy] = max(widths.get(dy, 0), abs(dx))
    return tuple(sorted(widths.items()))


def line_of_sight(passable: np.ndarray, a: Cell, b: Cell) -> bool:
    """True if every cell of the Bresenham line a→b is passable, without cutting corners."""
    grid = np.asarray(passable, dtype=bool)
    return _sight(grid.ravel().tolist(), grid.shape[1], grid.shape[0], a, b)


def _sight(cells: list[bool], width: int, height: int, a: Cell, b: Cell) -> bool:
    """line_of_sight over a flat list of the grid: bresenham.line_cells' integer formula, cell by cell."""
    x0, y0 = int(a[0]), int(a[1])
    dx, dy = int(b[0]) - x0, int(b[1]) - y0
    n = max(abs(dx), abs(dy))
    adx, ady, two_n = abs(dx), abs(dy), 2 * n
    sx, sy = (dx > 0) - (dx < 0), (dy > 0) - (dy < 0)
    px = py = 0
    for t in range(n + 1):
        x = x0 + (sx * ((2 * t * adx + n) // two_n) if n else 0)
        y = y0 + (sy * ((2 * t * ady + n) // two_n) if n else 0)
        if not (0 <= x < width and 0 <= y < height) or not cells[y * width + x]:
            return False
        # A diagonal step passes two orthogonal cells; both must be passable (as in astar).
        if t and x != px and y != py and not (cells[py * width + x] and cells[y * width + px]):
            return False
        px, py = x, y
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
    grid = np.asarray(passable, dtype=bool)
    flat, height, width = grid.ravel().tolist(), grid.shape[0], grid.shape[1]
    kept = [cells[0]]
    for i in range(1, len(cells) - 1):
        if not _sight(flat, width, height, kept[-1], cells[i + 1]):
            kept.append(cells[i])
    kept.append(cells[-1])
    return kept
