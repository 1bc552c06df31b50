"""Is a straight move safe on what the robot knows? (2.2.4: Bresenham checks).

A robot only drives over terrain it knows: no cell within its body radius of
the path may be known occupied or undetermined, the cells must lie in its local
map, and most of the ground under the body at the destination must be known free.

``ClearanceMap`` answers the same question for many moves over one local map
(a view planner asks dozens per target): the obstacles are dilated by the body
disc once, so a line cell far from every obstacle is passed with one look-up,
and only line cells near one are checked disc cell by disc cell (issue 28).
The answers are those of ``move_is_clear``, move for move.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from agora.robot_core.bresenham import line_cells
from agora.robot_core.cells import UNDETERMINED, is_free, is_occupied
from agora.robot_core.local_map import LocalMap
from agora.robot_core.planning.astar import half_widths, inflate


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
    return np.asarray(band[((band - start) ** 2).sum(axis=1) > radius * radius])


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


def _line(x0: int, y0: int, x1: int, y1: int) -> list[tuple[int, int]]:
    """bresenham.line_cells as a list of (ix, iy): the same integer formula, without numpy for a few cells."""
    dx, dy = x1 - x0, y1 - y0
    n = max(abs(dx), abs(dy))
    if n == 0:
        return [(x0, y0)]
    adx, ady, two_n = abs(dx), abs(dy), 2 * n
    sx, sy = (dx > 0) - (dx < 0), (dy > 0) - (dy < 0)
    return [(x0 + sx * ((2 * t * adx + n) // two_n), y0 + sy * ((2 * t * ady + n) // two_n)) for t in range(n + 1)]


def _disc_sums(cells: np.ndarray, r: int) -> np.ndarray:
    """How many cells of the disc of disc_offsets(r) around each cell are set (outside the grid counts 0): the
    disc's rows as horizontal sums, as inflate ORs them (exact integer counts)."""
    side_y, side_x = cells.shape
    padded = np.pad(cells.astype(np.int32), r)
    along = [padded[:, r:r + side_x]]
    for w in range(1, r + 1):
        along.append(along[-1] + padded[:, r - w:r - w + side_x] + padded[:, r + w:r + w + side_x])
    sums = np.zeros((side_y, side_x), dtype=np.int32)
    for dy, w in half_widths(r):
        sums += along[w][r + dy:r + dy + side_y]
    return sums


class ClearanceMap:
    """move_is_clear and passes_near_obstacle for many moves over one local map and body radius.

    The map must not change while this is in use (a ProfitRequest's, or one
    iteration's). ``is_clear`` and ``passes_near_obstacle`` return what the
    functions of the same names return for the same arguments.
    """

    def __init__(self, local_map: LocalMap, *, radius_m: float) -> None:
        geometry = local_map.geometry
        self.local_map = local_map
        self.radius_m = radius_m
        self.cell_m = geometry.cell_m
        self.side = geometry.local_cells
        self.ix0, self.iy0 = geometry.origin_cells(local_map.index)
        r = self.r = int(np.ceil(radius_m / geometry.cell_m))
        grid = local_map.grid
        self.bad = is_occupied(grid) | (grid == UNDETERMINED)
        self.offsets = disc_offsets(r)
        # pad: line cells up to 2r outside the map are looked up; their discs reach r further.
        pad = self.pad = 2 * r
        inside = np.pad(self.bad, pad, constant_values=True)  # outside the map stops a move
        self.near_stop = inflate(inside, r)  # a dilation by the disc (binary_dilation with mask, faster)
        self._near_obstacle: np.ndarray | None = None  # built on first use (view planners never ask)
        self._free_flat = is_free(grid).ravel()
        self._disc_flat = self.offsets[:, 1] * self.side + self.offsets[:, 0]
        self._memo: dict[tuple[float, float, float, float], bool] = {}
        self._free_counts: list[int] | None = None  # known free cells in the disc around each cell, on first use

    def _share_free(self, ex: int, ey: int) -> float:
        """Share of the end disc at local cell (ex, ey) known free, as move_is_clear takes it (np.mean of
        the bools: count / size); -1 if the disc leaves the map (it reaches r cells along each axis)."""
        r, side = self.r, self.side
        if not (r <= ex < side - r and r <= ey < side - r):
            return -1.0
        if self._free_counts is None:
            self._free_counts = _disc_sums(self._free_flat.reshape(side, side), r).ravel().tolist()
        return self._free_counts[ey * side + ex] / len(self._disc_flat)

    def _cells(self, start_m: tuple[float, float], end_m: tuple[float, float]
               ) -> tuple[tuple[int, int], list[tuple[int, int]]]:
        cell = self.cell_m
        sx, sy = math.floor(start_m[0] / cell) - self.ix0, math.floor(start_m[1] / cell) - self.iy0
        ex, ey = math.floor(end_m[0] / cell) - self.ix0, math.floor(end_m[1] / cell) - self.iy0
        return (sx, sy), _line(sx, sy, ex, ey)

    def _near(self, near: np.ndarray, line: list[tuple[int, int]]) -> list[tuple[int, int]]:
        """Line cells whose disc may touch a flagged cell (all of them beyond the padded map)."""
        pad, limit = self.pad, self.side + 2 * self.pad
        flagged = []
        for x, y in line:
            px, py = x + pad, y + pad
            if not (0 <= px < limit and 0 <= py < limit) or near[py, px]:
                flagged.append((x, y))
        return flagged

    def _band(self, start: tuple[int, int], flagged: list[tuple[int, int]]) -> np.ndarray:
        band = (np.array(flagged)[:, None, :] + self.offsets[None, :, :]).reshape(-1, 2)
        return np.asarray(band[((band - np.array(start)) ** 2).sum(axis=1) > self.r * self.r])

    def is_clear(self, start_m: tuple[float, float], end_m: tuple[float, float]) -> bool:
        """move_is_clear(local_map, start_m, end_m, radius_m=radius_m)."""
        key = (start_m[0], start_m[1], end_m[0], end_m[1])
        known = self._memo.get(key)
        if known is None:
            known = self._memo[key] = self._is_clear(start_m, end_m)
        return known

    def _is_clear(self, start_m: tuple[float, float], end_m: tuple[float, float]) -> bool:
        start, line = self._cells(start_m, end_m)
        flagged = self._near(self.near_stop, line)
        if flagged:
            band = self._band(start, flagged)
            side = self.side
            if np.any((band < 0) | (band >= side)):
                return False
            if self.bad[band[:, 1], band[:, 0]].any():
                return False
        ex, ey = line[-1]
        if not (0 <= ex < self.side and 0 <= ey < self.side):
            return False
        share = self._share_free(ex, ey)
        return share >= 0.0 and share >= KNOWN_FREE_AT_DESTINATION

    def passes_near_obstacle(self, start_m: tuple[float, float], end_m: tuple[float, float]) -> bool:
        """passes_near_obstacle(local_map, start_m, end_m, radius_m=radius_m)."""
        if self._near_obstacle is None:
            # Outside the map is no obstacle to pass near.
            beside = np.pad(self.bad, self.pad, constant_values=False)
            self._near_obstacle = inflate(beside, self.r)
        start, line = self._cells(start_m, end_m)
        flagged = self._near(self._near_obstacle, line)
        if not flagged:
            return False
        band = self._band(start, flagged)
        side = self.side
        band = band[np.all((band >= 0) & (band < side), axis=1)]
        return bool(self.bad[band[:, 1], band[:, 0]].any())
