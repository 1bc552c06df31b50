"""How a robot keeps its maps (2.2.4, 3.2.2): pure helpers for the robot actor.

- ``overlay``: merge one grid into another over their overlap (the local map
  the robot leaves into the one it enters; its own data into a wider map);
- ``mark_disc_free``: the ground the robot stands on is known free;
- ``neighbourhood``: the geometry and index of a wider map around a local map;
- ``submission_of``: the local map as the aggregator will buy it (scans within emax).
"""

from __future__ import annotations

import numpy as np

from robot_core import rle
from robot_core.cells import encode_cells, merge_cells
from robot_core.local_map import LocalMap, MapGeometry
from robot_core.wire import pose_data
from schemas.mapping import LocalMapSubmission, ScanRecord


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
    return (xx + ox - cx) ** 2 + (yy + oy - cy) ** 2 <= radius * radius


def mark_disc_free(local_map: LocalMap, centre_m: tuple[float, float], *, radius_m: float,
                   error_scale: float) -> None:
    """Mark the cells of a disc as known free in the map's base (and redraw)."""
    base = local_map.base.copy()
    base[_disc(local_map, centre_m, radius_m)] = encode_cells(False, 0.0, error_scale=error_scale)
    local_map.rebase(base, error_scale=error_scale)


def mark_disc_occupied(local_map: LocalMap, centre_m: tuple[float, float], *, radius_m: float) -> None:
    """Mark a disc as occupied in the working grid only (a robot standing there, for planning)."""
    local_map.grid[_disc(local_map, centre_m, radius_m)] = encode_cells(True, 0.0, error_scale=1.0)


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
        rid=rid, seq=seq, index=tuple(local_map.index), cells_rle=rle.compress(local_map.grid),
        scans=[ScanRecord(scan_id=r.scan_id, pose=pose_data(r.pose), error_cells2=r.error_cells2) for r in readings])
