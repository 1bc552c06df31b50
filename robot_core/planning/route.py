"""Routes for FOLLOW_PATH: between local maps, and across one on known free terrain (4.2.4–4.3).

Two scales, as the thesis's robots navigate (fig. 4.26): ``coarse_route`` is A*
over the wide-area grid of local maps (which maps to pass through on the way to
another one), and ``local_path`` is A* over the robot's local map (how to get
around what it has seen). The local planner follows the rule of 2.2.4 that a
robot only drives over terrain it knows: a path cell must be known free, and no
known obstacle (occupied or undetermined cell) or the map's edge may lie within
the robot's body radius of it — the same disc ``planning.clearance.move_is_clear``
checks a move against. Unmapped cells are not passable but, as in that check,
they do not push the path away. The map changes as the robot senses, so the
caller replans every iteration.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import label
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from agora.robot_core.cells import UNDETERMINED, is_free, is_occupied
from agora.robot_core.local_map import LocalMap
from agora.robot_core.planning.astar import Cell, astar, inflate, smooth

Point = tuple[float, float]


def coarse_route(traversable: np.ndarray, start: Cell, goal: Cell) -> list[Cell] | None:
    """Local maps ``(i, j)`` from start to goal, both included, or None if goal cannot be reached.

    traversable: bool grid (maps_per_axis × maps_per_axis) indexed ``[j, i]``, True
        where the robot may pass through that local map. The start map is where
        the robot is and counts as traversable.
    Diagonal steps between maps are allowed where both maps beside them are
    traversable (neighbouring local maps overlap, diagonal ones at a corner).
    """
    grid = np.asarray(traversable, dtype=bool)
    if grid.ndim != 2 or grid.shape[0] != grid.shape[1]:
        raise ValueError(f"traversable must be a square grid, got shape {grid.shape}")
    return astar(grid, start, goal, diagonal=True)


_STEPS = tuple((dx, dy) for dx in (-1, 0, 1) for dy in (-1, 0, 1) if dx or dy)


def coarse_route_steps(traversable: np.ndarray, start: Cell) -> np.ndarray:
    """Steps of ``coarse_route`` from start to every local map, in one Dijkstra pass (issue 28).

    Returns an int grid like ``traversable``: at ``[j, i]``, ``len(route) - 1`` of the
    route ``coarse_route`` finds to ``(i, j)`` when that goal map is made traversable
    (as WIDE_AREA_EXPLORATION asks for every candidate), or -1 if there is none.
    The same number, not an approximation: A* returns a cheapest route, and a
    route's cost a + b·√2 (a straight, b diagonal steps) fixes a and b, so every
    cheapest route has the same a + b steps. A goal that is not traversable is
    entered from its cheapest traversable neighbour (no route passes through it,
    and no cheapest one uses it as a corner: stepping into it is shorter).
    """
    open_cells = np.array(traversable, dtype=bool)
    if open_cells.ndim != 2:
        raise ValueError(f"traversable must be 2-D, got shape {open_cells.shape}")
    height, width = open_cells.shape
    sx, sy = int(start[0]), int(start[1])
    open_cells[sy, sx] = True
    index = np.arange(height * width).reshape(height, width)
    sources, targets, weights = [], [], []
    for dx, dy in _STEPS:
        # Every step (x, y) -> (x + dx, y + dy) between open cells, without cutting a corner.
        ys, ye = max(0, -dy), height - max(0, dy)
        xs, xe = max(0, -dx), width - max(0, dx)
        ok = open_cells[ys:ye, xs:xe] & open_cells[ys + dy:ye + dy, xs + dx:xe + dx]
        if dx and dy:
            ok &= open_cells[ys:ye, xs + dx:xe + dx] & open_cells[ys + dy:ye + dy, xs:xe]
        sources.append(index[ys:ye, xs:xe][ok])
        targets.append(index[ys + dy:ye + dy, xs + dx:xe + dx][ok])
        weights.append(np.full(int(ok.sum()), math.sqrt(2.0) if dx and dy else 1.0))
    graph = csr_matrix((np.concatenate(weights), (np.concatenate(sources), np.concatenate(targets))),
                       shape=(height * width, height * width))
    reached = dijkstra(graph, indices=sy * width + sx).reshape(height, width)
    cost = np.where(open_cells, reached, np.inf)
    for dx, dy in _STEPS:
        # A goal (x, y) entered from its neighbour (x - dx, y - dy).
        ys, ye = max(0, dy), height + min(0, dy)
        xs, xe = max(0, dx), width + min(0, dx)
        via = reached[ys - dy:ye - dy, xs - dx:xe - dx] + (math.sqrt(2.0) if dx and dy else 1.0)
        if dx and dy:
            corner = open_cells[ys:ye, xs - dx:xe - dx] & open_cells[ys - dy:ye - dy, xs:xe]
            via = np.where(corner, via, np.inf)
        np.minimum(cost[ys:ye, xs:xe], via, out=cost[ys:ye, xs:xe])
    return _steps_of(cost)


def _steps_of(cost: np.ndarray) -> np.ndarray:
    """a + b for each cost a + b·√2 (a, b whole numbers ≥ 0), -1 where the cost is infinite."""
    steps = np.full(cost.shape, -1, dtype=np.int64)
    finite = np.isfinite(cost)
    if not finite.any():
        return steps
    c = cost[finite]
    diagonal = np.arange(int(c.max() / math.sqrt(2.0)) + 2)
    straight = c[:, None] - diagonal[None, :] * math.sqrt(2.0)
    whole = (np.abs(straight - np.rint(straight)) < 1e-6) & (straight > -1e-6)
    if not whole.any(axis=1).all():
        raise AssertionError("a route cost that is not a + b·√2")
    first = whole.argmax(axis=1)  # the one decomposition (√2 is irrational; costs are far below 1e6)
    steps[finite] = np.rint(straight[np.arange(len(c)), first]).astype(np.int64) + diagonal[first]
    return steps


def radius_cells(radius_m: float, cell_m: float) -> int:
    """Body radius in whole cells, rounded up as planning.clearance rounds it."""
    if radius_m < 0:
        raise ValueError(f"radius_m must be >= 0, got {radius_m}")
    return int(np.ceil(radius_m / cell_m))


def passable_cells(local_map: LocalMap, *, radius_m: float) -> np.ndarray:
    """Bool grid ``[iy, ix]``: known free cells whose body disc touches no obstacle or map edge."""
    grid = local_map.grid
    r = radius_cells(radius_m, local_map.geometry.cell_m)
    blocked = is_occupied(grid) | (grid == UNDETERMINED)
    if r > 0:
        near = inflate(np.pad(blocked, r, constant_values=True), r)[r:-r, r:-r]
    else:
        near = blocked
    return np.asarray(is_free(grid) & ~near)


def reachable_from(passable: np.ndarray, start: Cell) -> np.ndarray:
    """Cells connected to start through passable cells.

    4-connected flooding: with no corner cutting, 8-connected A* reaches exactly these.
    One connected-component labelling (scipy.ndimage.label) of the passable cells with the start's own.
    """
    cells = np.array(passable, dtype=bool)
    cells[start[1], start[0]] = True
    labels, _ = label(cells)
    return np.asarray(labels == labels[start[1], start[0]])


def _coarsen(passable: np.ndarray, step_cells: int) -> np.ndarray:
    """Blocks of step × step cells, passable only if every cell in them is (so never less safe)."""
    if step_cells == 1:
        return passable.copy()
    n_y, n_x = passable.shape[0] // step_cells, passable.shape[1] // step_cells
    cropped = passable[:n_y * step_cells, :n_x * step_cells]
    # An AND of the step² strided views: what .all over the blocks gives, without its reduction (issue 28).
    out = cropped[0::step_cells, 0::step_cells].copy()
    for dy in range(step_cells):
        for dx in range(step_cells):
            if dx or dy:
                out &= cropped[dy::step_cells, dx::step_cells]
    return out


@dataclass(frozen=True)
class LocalPlan:
    """What the local map offers on the way to a point."""

    best_m: Point
    """The reachable passable place closest to the point (the robot's own, if nothing is closer) [m]."""
    best_distance_m: float
    """Distance from best_m to the point [m]."""
    waypoints_m: list[Point] | None
    """Smoothed path to best_m, excluding the start; None if best_m is not closer than the start."""


def plan_local(local_map: LocalMap, start_m: Point, toward_m: Point, *, radius_m: float,
               step_cells: int = 2) -> LocalPlan:
    """Plan across the local map from start_m toward toward_m (which may lie outside it).

    radius_m: the robot's body radius [m].
    step_cells: planning resolution [cells]: A* runs over blocks of step × step
        cells, a block passable only where all its cells are; 2 quarters the search.
    Raises ValueError if start_m is outside the local map.
    """
    if step_cells < 1:
        raise ValueError(f"step_cells must be >= 1, got {step_cells}")
    geometry = local_map.geometry
    ix0, iy0 = geometry.origin_cells(local_map.index)
    gx, gy = geometry.cell_of(*start_m)
    lx, ly = gx - ix0, gy - iy0
    side = geometry.local_cells
    if not (0 <= lx < side and 0 <= ly < side):
        raise ValueError(f"start {start_m} is outside local map {local_map.index}")
    coarse = _coarsen(passable_cells(local_map, radius_m=radius_m), step_cells)
    start = (min(lx // step_cells, coarse.shape[1] - 1), min(ly // step_cells, coarse.shape[0] - 1))
    coarse[start[1], start[0]] = True  # the robot is there
    reach = reachable_from(coarse, start)
    if np.count_nonzero(reach) == 1:
        # Stuck within the clearance kept around a wall or another robot's keep-off disc: the known free ground
        # under its body is passable too, so that it can plan its way out. Only then: a robot with room to move
        # that bridged two areas with its body would plan one way from the bridge and the other way off it.
        rows, cols = np.mgrid[0:coarse.shape[0], 0:coarse.shape[1]]
        under = np.hypot((cols + 0.5) * step_cells - (lx + 0.5), (rows + 0.5) * step_cells - (ly + 0.5)) \
            <= radius_m / geometry.cell_m
        coarse |= under & _coarsen(is_free(local_map.grid), step_cells)
        reach = reachable_from(coarse, start)

    # Block centres in world metres.
    block_m = step_cells * geometry.cell_m
    centres_x = (ix0 * geometry.cell_m) + (np.arange(coarse.shape[1]) + 0.5) * block_m
    centres_y = (iy0 * geometry.cell_m) + (np.arange(coarse.shape[0]) + 0.5) * block_m
    distance = np.hypot(centres_x[None, :] - toward_m[0], centres_y[:, None] - toward_m[1])
    distance = np.where(reach, distance, np.inf)
    flat = int(np.argmin(distance))  # ties: lowest iy, then ix
    by, bx = divmod(flat, coarse.shape[1])
    best_m = (float(centres_x[bx]), float(centres_y[by]))
    best_distance_m = float(distance[by, bx])
    start_distance_m = math.hypot(start_m[0] - toward_m[0], start_m[1] - toward_m[1])
    if (bx, by) == start or not best_distance_m < start_distance_m:
        return LocalPlan(best_m=best_m, best_distance_m=best_distance_m, waypoints_m=None)
    path = astar(coarse, start, (bx, by), diagonal=True)
    assert path is not None, "the flooded region is connected"
    waypoints = [(float(centres_x[x]), float(centres_y[y])) for x, y in smooth(path, coarse)[1:]]
    return LocalPlan(best_m=best_m, best_distance_m=best_distance_m, waypoints_m=waypoints)


def local_path(local_map: LocalMap, start_m: Point, toward_m: Point, *, radius_m: float,
               step_cells: int = 2) -> list[Point] | None:
    """World-metre waypoints (excluding the start) to the reachable known-free place closest to toward_m.

    A* over the local map's known free cells kept a body radius away from known
    obstacles and the map's edge (unmapped and occupied cells are never passable;
    the robot's own cell always is), toward the reachable one closest (Euclidean)
    to toward_m, which may lie outside the local map; smoothed by string-pulling.
    None if nothing reachable is closer to toward_m than the start.
    """
    return plan_local(local_map, start_m, toward_m, radius_m=radius_m, step_cells=step_cells).waypoints_m
