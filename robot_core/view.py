"""What one camera view is expected to map (2.2.4, 4.2.4).

The camera sees a ground footprint from ``near`` to ``far`` ahead of the robot
and ``fov`` wide. Evaluating a target, a robot counts the cells of its local map
that are still unmapped inside the footprint from the pose its plan ends at:
that is the map data, and so the revenue, the view can earn.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from agora.robot_core.cells import UNMAPPED, is_mapped, is_occupied
from agora.robot_core.geometry import Pose
from agora.robot_core.local_map import LocalMap


@lru_cache(maxsize=16)
def footprint_rays(near_m: float, far_m: float, fov_rad: float, spacing_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Sample rays over the camera's field of view, in the robot frame (x forward, y left).

    Returns ``(points, in_footprint)``: points (n_rays, n_ranges, 2) [m] from the
    robot out to ``far_m``, and a mask of the samples at or beyond ``near_m``.
    Samples nearer than ``near_m`` are not seen but can hide what lies behind.
    """
    n_rays = max(3, int(math.ceil(far_m * fov_rad / spacing_m)) + 1)
    angles = np.linspace(-fov_rad / 2, fov_rad / 2, n_rays)
    ranges = np.arange(spacing_m, far_m + 1e-9, spacing_m)
    points = np.stack([np.cos(angles)[:, None] * ranges[None, :], np.sin(angles)[:, None] * ranges[None, :]],
                      axis=-1)
    in_footprint = np.broadcast_to(ranges[None, :] >= near_m, points.shape[:2]).copy()
    points.setflags(write=False)
    in_footprint.setflags(write=False)
    return points, in_footprint


def unmapped_in_view(local_map: LocalMap, pose: Pose, rays: tuple[np.ndarray, np.ndarray]) -> int:
    """Distinct unmapped cells of the local map that the camera would see from ``pose``.

    Along each ray, cells behind a cell known to be occupied are hidden.
    """
    points, in_footprint = rays
    g = local_map.geometry
    c, s = math.cos(pose.theta_rad), math.sin(pose.theta_rad)
    x = pose.x_m + points[..., 0] * c - points[..., 1] * s
    y = pose.y_m + points[..., 0] * s + points[..., 1] * c
    ox, oy = g.origin_cells(local_map.index)
    lx = np.floor(x / g.cell_m).astype(np.int64) - ox
    ly = np.floor(y / g.cell_m).astype(np.int64) - oy
    side = g.local_cells
    inside = (lx >= 0) & (lx < side) & (ly >= 0) & (ly < side)
    values = np.full(points.shape[:2], UNMAPPED, dtype=np.uint8)
    values[inside] = local_map.grid[ly[inside], lx[inside]]
    blocking = is_occupied(values)
    # A sample is hidden if an occupied sample lies strictly before it on its ray.
    hidden = np.cumsum(blocking, axis=1) - blocking > 0
    seen = in_footprint & inside & ~hidden & ~is_mapped(values)
    marked = np.zeros(side * side, dtype=bool)  # distinct cells: a mark per cell, not a sort (np.unique)
    marked[ly[seen] * side + lx[seen]] = True
    return int(np.count_nonzero(marked))


_OUTSIDE_OR_MAPPED, _COUNTED, _BLOCKING = 0, 1, 2


class ViewCounter:
    """unmapped_in_view over one local map for many poses (a ProfitRequest's targets, issue 28).

    The map is classified once into a code per cell (0: mapped and not occupied, 1: would be counted,
    2: hides what lies behind), with a border of 0 that every sample beyond the map is clipped onto, so a
    view is one gather of codes; the counts are unmapped_in_view's, pose for pose.
    """

    def __init__(self, local_map: LocalMap, rays: tuple[np.ndarray, np.ndarray]) -> None:
        points, self.in_footprint = rays
        self.forward, self.left = np.ascontiguousarray(points[..., 0]), np.ascontiguousarray(points[..., 1])
        g = local_map.geometry
        self.cell_m, self.side = g.cell_m, g.local_cells
        self.ox, self.oy = g.origin_cells(local_map.index)
        grid = local_map.grid
        code = np.where(is_occupied(grid), _BLOCKING, np.where(is_mapped(grid), _OUTSIDE_OR_MAPPED, _COUNTED))
        self.codes = np.pad(code.astype(np.uint8), 1, constant_values=_OUTSIDE_OR_MAPPED).ravel()

    def unmapped(self, pose: Pose) -> int:
        """unmapped_in_view(local_map, pose, rays)."""
        c, s = math.cos(pose.theta_rad), math.sin(pose.theta_rad)
        x = pose.x_m + self.forward * c - self.left * s
        y = pose.y_m + self.forward * s + self.left * c
        side = self.side
        # Whole numbers as floats (exact far beyond a map's size), clipped to the border ring (-1 or side),
        # which holds 0: beyond the map nothing counts or hides; one conversion to indices at the end.
        lx = np.minimum(np.maximum(np.floor(x / self.cell_m) - self.ox, -1.0), side) + 1.0
        ly = np.minimum(np.maximum(np.floor(y / self.cell_m) - self.oy, -1.0), side) + 1.0
        padded = (ly * (side + 2) + lx).astype(np.int64)
        codes = self.codes[padded]
        # Hidden: behind an occupied sample on the ray. unmapped_in_view takes "strictly behind"; "at or
        # behind" differs only at the occupied samples, which are never counted.
        behind = np.logical_or.accumulate(codes == _BLOCKING, axis=1)
        seen = (codes == _COUNTED) & self.in_footprint & ~behind
        marked = np.zeros((side + 2) * (side + 2), dtype=bool)
        marked[padded[seen]] = True
        return int(np.count_nonzero(marked))
