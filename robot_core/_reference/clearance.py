"""Is a straight move safe on what the robot knows? (2.2.4: Bresenham checks).

A robot only drives over terrain it knows: no cell within its body radius of
the path may be known occupied or undetermined, the cells must lie in its local
map, and most of the ground under the body at the destination must be known free.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from agora.robot_core.bresenham import line_cells  # unchanged by the speed-ups: no copy needed
from agora.robot_core.cells import UNDETERMINED, is_free, is_occupied
from agora.robot_core.local_map import LocalMap


KNOWN_FREE_AT_DESTINATION = 0.6
"""Share of the body's disc at the end of a move that must be known free."""


@lru_cache(maxsize=8)
def disc_offsets(radius_cells: int) -> np.ndarray:
    """(N, 2) cell offsets (dx, dy) of a disc of the given radius."""
    span = np.arange(-radius_cells, radius_cells + 1)
    dx, dy = np.meshgrid(span, span, indexing="xy")
    inside = (dx.ravel() ** 2 + dy.ravel() ** 2) <= radius_cells * radius_cells
    offsets = np.column_stack([dx.ravel(), dy.ravel()])[inside]
    offsets.setflags(write=False)
    return offsets


def _swept_band(local_map: LocalMap, start_m: tuple[float, float], end_m: tuple[float, float],
                radius_m: float) -> np.ndarray:
    """(N, 2) local-map cells (ix, iy) a disc of ``radius_m`` sweeps driving from start to end,
    leaving out those under it at the start; they may lie outside the local map."""
    geometry = local_map.geometry
    ix0, iy0 = geometry.origin_cells(local_map.index)
    sx, sy = geometry.cell_of(*start_m)
    ex, ey = geometry.cell_of(*end_m)
    line = line_cells(sx - ix0, sy - iy0, ex - ix0, ey - iy0)
    radius = int(np.ceil(radius_m / geometry.cell_m))
    band = (line[:, None, :] + disc_offsets(radius)[None, :, :]).reshape(-1, 2)
    start = np.array([sx - ix0, sy - iy0])
    return band[((band - start) ** 2).sum(axis=1) > radius * radius]


def move_is_clear(local_map: LocalMap, start_m: tuple[float, float], end_m: tuple[float, float], *,
                  radius_m: float) -> bool:
    """True if a body of ``radius_m`` can drive from start to end on known terrain.

    What lies under the body where it stands cannot stop it (it is already
    there, and its estimate may put it a little into a wall it touches): only
    the ground it sweeps beyond its start disc is checked.
    """
    geometry = local_map.geometry
    band = _swept_band(local_map, start_m, end_m, radius_m)
    side = geometry.local_cells
    if np.any((band < 0) | (band >= side)):
        return False
    values = local_map.grid[band[:, 1], band[:, 0]]
    if np.any(is_occupied(values)) or np.any(values == UNDETERMINED):
        return False
    # The destination must be ground the robot has seen: most of the body's disc there known free
    # (scans leave pin-holes between their samples, so not every single cell need be).
    ix0, iy0 = geometry.origin_cells(local_map.index)
    ex, ey = geometry.cell_of(*end_m)
    end_disc = disc_offsets(int(np.ceil(radius_m / geometry.cell_m))) + np.array([ex - ix0, ey - iy0])
    if np.any((end_disc < 0) | (end_disc >= side)):
        return False
    return bool(np.mean(is_free(local_map.grid[end_disc[:, 1], end_disc[:, 0]])) >= KNOWN_FREE_AT_DESTINATION)


def passes_near_obstacle(local_map: LocalMap, start_m: tuple[float, float], end_m: tuple[float, float], *,
                         radius_m: float) -> bool:
    """True if a disc of ``radius_m`` driving from start to end would sweep a known obstacle
    (occupied or undetermined) of the local map, beyond the cells it covers at the start."""
    band = _swept_band(local_map, start_m, end_m, radius_m)
    side = local_map.geometry.local_cells
    band = band[np.all((band >= 0) & (band < side), axis=1)]
    values = local_map.grid[band[:, 1], band[:, 0]]
    return bool(np.any(is_occupied(values)) or np.any(values == UNDETERMINED))
