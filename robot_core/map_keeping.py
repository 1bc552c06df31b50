"""How a robot keeps its maps (2.2.4, 3.2.2): pure helpers for the robot actor.

- ``overlay``: merge one grid into another over their overlap (the local map
  the robot leaves into the one it enters; its own data into a wider map);
- ``mark_disc_free``: the ground the robot stands on is known free;
- ``with_bumps``, ``mark_path_free``: for planning, where the bumper found an
  obstacle is occupied, and the ground the robot drove over is free;
- ``neighbourhood``: the geometry and index of a wider map around a local map;
- ``submission_of``: the local map as the aggregator will buy it (scans within emax).
"""

from __future__ import annotations

import numpy as np

from agora.robot_core import rle
from agora.robot_core.cells import encode_cells, is_mapped, merge_cells
from agora.robot_core.local_map import LocalMap, MapGeometry
from agora.robot_core.planning.clearance import disc_offsets
from agora.robot_core.wire import pose_data
from agora.schemas.mapping import LocalMapSubmission, ScanRecord


def overlay(dest: np.ndarray, dest_origin: tuple[int, int], src: np.ndarray, src_origin: tuple[int, int]) -> None:
    """Merge ``src`` into ``dest`` (in place) where they overlap; origins are global (ix, iy) cells."""
    (dx, dy), (sx, sy) = dest_origin, src_origin
    x0, y0 = max(dx, sx), max(dy, sy)
    x1, y1 = min(dx + dest.shape[1], sx + src.shape[1]), min(dy + dest.shape[0], sy + src.shape[0])
    if x0 >= x1 or y0 >= y1:
        return
    region = (slice(y0 - dy, y1 - dy), slice(x0 - dx, x1 - dx))
    dest[region], _ = merge_cells(dest[region], src[y0 - sy:y1 - sy, x0 - sx:x1 - sx])


def _disc(local_map: LocalMap, centre_m: tuple[float, float], radius_m: float) -> np.ndarray:
    g = local_map.geometry
    radius = int(np.ceil(radius_m / g.cell_m))
    cx, cy = g.cell_of(*centre_m)
    ox, oy = g.origin_cells(local_map.index)
    yy, xx = np.mgrid[0:g.local_cells, 0:g.local_cells]
    inside: np.ndarray = (xx + ox - cx) ** 2 + (yy + oy - cy) ** 2 <= radius * radius
    return inside


def mark_disc_free(local_map: LocalMap, centre_m: tuple[float, float], *, radius_m: float,
                   error_scale: float) -> None:
    """Mark the cells of a disc as known free in the map's base (and redraw)."""
    base = local_map.base.copy()
    base[_disc(local_map, centre_m, radius_m)] = encode_cells(False, 0.0, error_scale=error_scale)
    local_map.rebase(base, error_scale=error_scale)


def mark_disc_occupied(local_map: LocalMap, centre_m: tuple[float, float], *, radius_m: float) -> None:
    """Mark a disc as occupied in the working grid only (a robot standing there, for planning)."""
    local_map.grid[_disc(local_map, centre_m, radius_m)] = encode_cells(True, 0.0, error_scale=1.0)


def with_bumps(local_map: LocalMap, bumps_m: list[tuple[float, float]], *, radius_m: float) -> LocalMap:
    """A copy of the local map to decide on, with the places the bumper found an obstacle marked occupied.

    The camera sees the floor 0.22 m ahead and beyond: an obstacle nearer than
    that (a wall the error put closer than the map says) only shows as a bump.
    Behaviours plan on this copy so that they do not drive into it again; the
    map the robot sells keeps only what the camera saw.
    """
    view = LocalMap.from_base(local_map.geometry, local_map.index, local_map.grid)
    for bump in bumps_m:
        mark_disc_occupied(view, bump, radius_m=radius_m)
    return view


def mark_path_free(local_map: LocalMap, points_m: list[tuple[float, float]], *, radius_m: float,
                   margin_m: float = 0.0) -> None:
    """Mark the ground a body of ``radius_m`` swept along a path as free, in the working grid only.

    The robot drove there, so in its own frame nothing stands there, although its
    camera (looking ahead, with gaps between the views of a turn) may never have
    seen all of it. Unmapped cells up to ``margin_m`` beyond the body count as free
    too: the gaps between views along a path it drove are floor far more often
    than not, and its error puts the true path about that far off. For planning
    the way back only; what the robot sells is untouched.
    """
    body = _swept(local_map, points_m, radius_m)
    free = encode_cells(False, 0.0, error_scale=1.0)
    if margin_m > 0.0:
        near = _swept(local_map, points_m, radius_m + margin_m)
        local_map.grid[near & ~is_mapped(local_map.grid)] = free
    local_map.grid[body] = free


def _swept(local_map: LocalMap, points_m: list[tuple[float, float]], radius_m: float) -> np.ndarray:
    """Bool grid [iy, ix] of the cells a disc of radius_m covers moving along the points."""
    g = local_map.geometry
    ox, oy = g.origin_cells(local_map.index)
    side = g.local_cells
    mask = np.zeros((side, side), dtype=bool)
    offsets = disc_offsets(int(np.ceil(radius_m / g.cell_m)))
    cells = []
    # Consecutive points; a single point pairs with itself (a disc): the shorter list ends the pairs.
    for (x0, y0), (x1, y1) in zip(points_m, points_m[1:] or points_m, strict=False):
        steps = max(1, int(np.ceil(np.hypot(x1 - x0, y1 - y0) / g.cell_m)))
        t = np.linspace(0.0, 1.0, steps + 1)
        cells.append(np.floor(np.column_stack([x0 + t * (x1 - x0), y0 + t * (y1 - y0)]) / g.cell_m).astype(np.int64))
    if not cells:
        return mask
    centres = np.unique(np.concatenate(cells), axis=0) - (ox, oy)
    swept = (centres[:, None, :] + offsets[None, :, :]).reshape(-1, 2)
    swept = swept[((swept >= 0) & (swept < side)).all(axis=1)]
    mask[swept[:, 1], swept[:, 0]] = True
    return mask


def neighbourhood(geometry: MapGeometry, index: tuple[int, int], *, maps: int) -> tuple[MapGeometry, tuple[int, int]]:
    """A map ``maps`` grid steps a side centred on local map ``index`` (clamped to the environment)."""
    side = min(maps * geometry.step_cells, geometry.env_cells)
    wide = MapGeometry(env_cells=geometry.env_cells, local_cells=side, step_cells=geometry.step_cells,
                       target_cells=geometry.target_cells, cell_m=geometry.cell_m)
    top = wide.maps_per_axis - 1
    reach = (side - geometry.local_cells) // (2 * geometry.step_cells)
    return wide, (min(max(index[0] - reach, 0), top), min(max(index[1] - reach, 0), top))


def submission_of(local_map: LocalMap, *, rid: str, seq: int, emax: float) -> LocalMapSubmission | None:
    """The local map for sale: redrawn from the scans taken within emax (3.2.2), or None if there are none."""
    readings = [r for r in local_map.readings if r.error_cells2 <= emax]
    if not readings:
        return None
    if len(readings) != len(local_map.readings):
        local_map.redraw(error_scale=emax, readings=readings)
    return LocalMapSubmission(
        rid=rid, seq=seq, index=local_map.index, cells_rle=rle.compress(local_map.grid),
        scans=[ScanRecord(scan_id=r.scan_id, pose=pose_data(r.pose), error_cells2=r.error_cells2) for r in readings])
