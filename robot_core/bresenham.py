"""Integer Bresenham lines and path checks on occupancy grids (thesis 2.2.4).

Robots check a planned move against their local map with Bresenham's line
algorithm [136]: a robot only crosses terrain it knows to be free, so
unmapped and undetermined cells block a path just like occupied ones.
"""

from __future__ import annotations

import numpy as np

from agora.robot_core.cells import is_free


def line_cells(ix0: int, iy0: int, ix1: int, iy1: int) -> np.ndarray:
    """The cells of the Bresenham line from (ix0, iy0) to (ix1, iy1), both ends included.

    Returns an (N, 2) int64 array of ``(ix, iy)`` rows, N = max(|dx|, |dy|) + 1,
    one cell per step along the major axis. Integer arithmetic only; the minor
    coordinate is the ideal line's value rounded half away from the start.
    """
    dx, dy = int(ix1) - int(ix0), int(iy1) - int(iy0)
    n = max(abs(dx), abs(dy))
    if n == 0:
        return np.array([[int(ix0), int(iy0)]], dtype=np.int64)
    t = np.arange(n + 1, dtype=np.int64)

    def along(delta: int) -> np.ndarray:
        # round(t * |delta| / n) in integers: (2 t |delta| + n) // 2n
        steps: np.ndarray = np.sign(delta) * ((2 * t * abs(delta) + n) // (2 * n))
        return steps

    return np.column_stack((int(ix0) + along(dx), int(iy0) + along(dy)))


def path_is_free(
    grid: np.ndarray,
    start: tuple[int, int],
    end: tuple[int, int],
    *,
    radius_cells: int = 0,
) -> bool:
    """True if every cell within radius_cells of the line start→end is inside grid and free.

    grid: uint8 cells indexed ``[iy, ix]``.
    start, end: ``(ix, iy)`` cell indices in grid's own coordinates.
    radius_cells: half-width of the square band checked around each line cell [cells]
        (the robot's clearance).
    """
    if radius_cells < 0:
        raise ValueError(f"radius_cells must be >= 0, got {radius_cells}")
    cells = np.asarray(grid)
    line = line_cells(start[0], start[1], end[0], end[1])
    span = np.arange(-radius_cells, radius_cells + 1)
    offsets = np.stack(np.meshgrid(span, span, indexing="ij"), axis=-1).reshape(-1, 2)
    band = (line[:, None, :] + offsets[None, :, :]).reshape(-1, 2)
    ix, iy = band[:, 0], band[:, 1]
    height, width = cells.shape
    if np.any((ix < 0) | (ix >= width) | (iy < 0) | (iy >= height)):
        return False
    return bool(np.all(is_free(cells[iy, ix])))
