"""What no robot on this floor could send (docs/architecture.md, the trust model; 2.2.4, 3.2.2).

Pure checks that need the floor's geometry, so they live with the service that
knows it (generic ones, finite numbers, PSD covariances and int64 counters, are
in ``schemas/checks.py`` and run on every decode). Each returns ``None`` or a
:class:`Problem` naming the offending field; the aggregator refuses the message
with it and changes nothing.

- Poses (a robot's state, its target and plan, the scans of a submission) must
  lie on the floor, give or take :data:`OFF_FLOOR_MARGIN_M` of dead-reckoning drift.
- A submission's cells must be supported by its own scans: every cell that
  would improve the global map lies within :data:`SENSOR_REACH_M` of a scan
  pose, and claims no smaller error than the best such scan had (one encoding
  level of slack). An 84x84 map of error-free obstacles with no scans is not data.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from agora.robot_core.cells import MAX_LEVEL, decode_error
from agora.robot_core.local_map import MapGeometry
from agora.schemas.common import PoseData
from agora.schemas.mapping import ScanRecord
from agora.schemas.robot import RobotState

OFF_FLOOR_MARGIN_M = 0.5
"""How far beyond the floor's edge an estimated position may drift [m] (dead reckoning is not exact)."""
SENSOR_REACH_M = 1.0
"""Farthest a robot's sensor draws a cell from where it stood [m]; the thesis's camera sees 0.22-0.44 m ahead
(4.2.3), this leaves room for other sensors and for the cell and pose quantisation."""
SCAN_BIN_M = 0.1
"""Scan poses this close together count as one place for the support check [m]."""


@dataclass(frozen=True)
class Problem:
    field: str
    message: str


def point_problem(x_m: float, y_m: float, geometry: MapGeometry, *, field: str) -> Problem | None:
    """A point [m] off the floor (beyond the drift margin), or not finite."""
    lo, hi = -OFF_FLOOR_MARGIN_M, geometry.env_m + OFF_FLOOR_MARGIN_M
    if not (math.isfinite(x_m) and math.isfinite(y_m) and lo <= x_m <= hi and lo <= y_m <= hi):
        return Problem(field, f"({x_m:g}, {y_m:g}) m is off the {geometry.env_m:g} m floor")
    return None


def pose_problem(pose: PoseData, geometry: MapGeometry, *, field: str) -> Problem | None:
    return point_problem(pose.x_m, pose.y_m, geometry, field=field)


def state_problem(state: RobotState, geometry: MapGeometry) -> Problem | None:
    """A team report no robot on this floor could send."""
    if problem := pose_problem(state.pose, geometry, field="pose"):
        return problem
    if state.target is not None and (problem := point_problem(*state.target, geometry, field="target")):
        return problem
    for i, (x_m, y_m) in enumerate(state.plan_m):
        if problem := point_problem(x_m, y_m, geometry, field=f"plan_m[{i}]"):
            return problem
    return None


def scans_problem(scans: Iterable[ScanRecord], geometry: MapGeometry) -> Problem | None:
    for i, scan in enumerate(scans):
        if problem := pose_problem(scan.pose, geometry, field=f"scans[{i}].pose"):
            return problem
    return None


def unsupported_cells(cells: np.ndarray, improved: np.ndarray, scans: list[ScanRecord], *, geometry: MapGeometry,
                      index: tuple[int, int], error_scale: float) -> Problem | None:
    """Cells of a local map (``improved``: those that would change the global map) that the
    submission's own scans cannot have drawn."""
    count = int(np.count_nonzero(improved))
    if count == 0:
        return None
    if not scans:
        return Problem("scans", f"{count} cells improve the map but the submission carries no scan that saw them")
    iy, ix = np.nonzero(improved)
    ox, oy = geometry.origin_cells(index)
    cx = ((ix + ox + 0.5) * geometry.cell_m).astype(np.float32)
    cy = ((iy + oy + 0.5) * geometry.cell_m).astype(np.float32)
    # Scans from nearly one place support nearly the same cells: one pose per SCAN_BIN_M square (its best
    # error), the reach grown by the square's half-diagonal. Robots scan every few centimetres, so this
    # cuts the work several-fold and never refuses what the scans themselves would support.
    px = np.array([s.pose.x_m for s in scans])
    py = np.array([s.pose.y_m for s in scans])
    err = np.array([s.error_cells2 for s in scans])
    bins: dict[tuple[int, int], float] = {}
    for key, e in zip(zip((px // SCAN_BIN_M).astype(np.int64).tolist(), (py // SCAN_BIN_M).astype(np.int64).tolist(),
                          strict=True), err.tolist(), strict=True):
        bins[key] = min(e, bins.get(key, math.inf))
    bx = np.array([(k[0] + 0.5) * SCAN_BIN_M for k in bins], dtype=np.float32)
    by = np.array([(k[1] + 0.5) * SCAN_BIN_M for k in bins], dtype=np.float32)
    berr = np.array(list(bins.values()))
    reach2 = (SENSOR_REACH_M + SCAN_BIN_M / math.sqrt(2)) ** 2
    best = np.full(count, np.inf)
    for start in range(0, len(berr), 64):  # bounded memory: 64 places x 7056 cells at a time
        sl = slice(start, start + 64)
        near = (cx[None, :] - bx[sl, None]) ** 2 + (cy[None, :] - by[sl, None]) ** 2 <= reach2
        best = np.minimum(best, np.where(near, berr[sl, None], np.inf).min(axis=0))
    if unseen := int(np.count_nonzero(~np.isfinite(best))):
        return Problem("cells_rle", f"{unseen} cells lie farther than {SENSOR_REACH_M:g} m from every scan pose "
                       "of the submission")
    claimed = decode_error(cells[iy, ix], error_scale=error_scale)
    slack = error_scale / MAX_LEVEL
    # The top level holds every error from emax up (encode_cells clips), so it claims no more than emax.
    if better := int(np.count_nonzero(claimed + slack < np.minimum(best, error_scale))):
        return Problem("cells_rle", f"{better} cells claim a smaller error than any scan that could have drawn "
                       "them")
    return None
