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

from agora.robot_core.cells import UNDETERMINED, is_free, is_occupied
from agora.robot_core.local_map import LocalMap
from agora.robot_core._reference.astar import Cell, astar, inflate, smooth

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
    return is_free(grid) & ~near


def reachable_from(passable: np.ndarray, start: Cell) -> np.ndarray:
    """Cells connected to start through passable cells.

    4-connected flooding: with no corner cutting, 8-connected A* reaches exactly these.
    Vectorised: grow the region one step per pass until it stops growing.
    """
    region = np.zeros_like(passable)
    region[start[1], start[0]] = True
    while True:
        grown = region.copy()
        grown[1:, :] |= region[:-1, :]
        grown[:-1, :] |= region[1:, :]
        grown[:, 1:] |= region[:, :-1]
        grown[:, :-1] |= region[:, 1:]
        grown &= passable
        grown[start[1], start[0]] = True
        if np.array_equal(grown, region):
            return region
        region = grown


def _coarsen(passable: np.ndarray, step_cells: int) -> np.ndarray:
    """Blocks of step × step cells, passable only if every cell in them is (so never less safe)."""
    if step_cells == 1:
        return passable.copy()
    n_y, n_x = passable.shape[0] // step_cells, passable.shape[1] // step_cells
    cropped = passable[:n_y * step_cells, :n_x * step_cells]
    return cropped.reshape(n_y, step_cells, n_x, step_cells).all(axis=(1, 3))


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
