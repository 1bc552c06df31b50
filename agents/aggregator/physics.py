"""What no robot on this floor could send (docs/architecture.md, the trust model; 2.2.4, 3.2.2).

Pure checks that need the floor's geometry, so they live with the service that
knows it (generic ones, finite numbers, PSD covariances and int64 counters, are
in ``schemas/checks.py`` and run on every decode). Each returns ``None`` or a
:class:`Problem` naming the offending field; the aggregator refuses the message
with it and changes nothing.

- Poses (a robot's state, its target and plan, the scans of a submission) must
  lie on the floor, give or take :attr:`Limits.off_floor_margin_m` of dead-reckoning drift.
- A submission's cells must be supported by its own scans: every cell that
  would improve the global map lies within :attr:`Limits.sensor_reach_m` of a scan
  pose, and claims no smaller error than the best such scan had (one encoding
  level of slack). An 84x84 map of error-free obstacles with no scans is not data.

Both limits come from the robot file (:meth:`Limits.of_robot`: the camera's range and
field of view), the one place that says what the robots' sensors reach.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from agora.robot_core.cells import MAX_LEVEL, decode_error
from agora.robot_core.local_map import MapGeometry
from agora.robot_core.motion import MotionParams, default_robot_file, load_robot_file
from agora.schemas.common import PoseData
from agora.schemas.mapping import ScanRecord
from agora.schemas.robot import RobotState

SCAN_BIN_M = 0.1
"""Scan poses this close together count as one place for the support check [m]."""


@dataclass(frozen=True)
class Limits:
    """What the robots of a mission can physically send, from their robot file."""

    sensor_reach_m: float
    """Farthest a robot's sensor draws a cell from where it stood [m]."""
    off_floor_margin_m: float
    """How far beyond the floor's edge an estimated position may lie [m]."""

    def __post_init__(self) -> None:
        if not (self.sensor_reach_m > 0 and self.off_floor_margin_m >= 0):
            raise ValueError(f"physical limits must be positive: {self}")

    @classmethod
    def of_robot(cls, motion: MotionParams, *, cell_m: float) -> Limits:
        """The camera sees the ground out to ``far_m`` ahead across its field of view (2.2.4, 4.2.3): its
        farthest cell lies ``far_m / cos(fov / 2)`` from the robot (0.455 m for the thesis's camera, and the
        farthest improving cell of honest submissions measured 0.454 m), plus a cell's diagonal for the
        quantisation of cells. A scan pose farther off the floor than that could draw nothing on it, so the
        same distance bounds the drift of an estimated position beyond the floor's edge."""
        reach_m = motion.camera_far_m / math.cos(motion.camera_fov_rad / 2) + math.sqrt(2) * cell_m
        return cls(sensor_reach_m=reach_m, off_floor_margin_m=reach_m)


@lru_cache(maxsize=4)
def default_limits(cell_m: float) -> Limits:
    """The limits of the shipped robot file (deploy/robots/default.toml), which daemons run."""
    return Limits.of_robot(load_robot_file(default_robot_file()), cell_m=cell_m)


@dataclass(frozen=True)
class Problem:
    field: str
    message: str


def point_problem(x_m: float, y_m: float, geometry: MapGeometry, *, limits: Limits, field: str) -> Problem | None:
    """A point [m] off the floor (beyond the drift margin), or not finite."""
    lo, hi = -limits.off_floor_margin_m, geometry.env_m + limits.off_floor_margin_m
    if not (math.isfinite(x_m) and math.isfinite(y_m) and lo <= x_m <= hi and lo <= y_m <= hi):
        return Problem(field, f"({x_m:g}, {y_m:g}) m is off the {geometry.env_m:g} m floor")
    return None


def pose_problem(pose: PoseData, geometry: MapGeometry, *, limits: Limits, field: str) -> Problem | None:
    return point_problem(pose.x_m, pose.y_m, geometry, limits=limits, field=field)


def state_problem(state: RobotState, geometry: MapGeometry, *, limits: Limits) -> Problem | None:
    """A team report no robot on this floor could send."""
    if problem := pose_problem(state.pose, geometry, limits=limits, field="pose"):
        return problem
    if state.target is not None and (problem := point_problem(*state.target, geometry, limits=limits,
                                                              field="target")):
        return problem
    for i, (x_m, y_m) in enumerate(state.plan_m):
        if problem := point_problem(x_m, y_m, geometry, limits=limits, field=f"plan_m[{i}]"):
            return problem
    return None


def scans_problem(scans: Iterable[ScanRecord], geometry: MapGeometry, *, limits: Limits) -> Problem | None:
    for i, scan in enumerate(scans):
        if problem := pose_problem(scan.pose, geometry, limits=limits, field=f"scans[{i}].pose"):
            return problem
    return None


def unsupported_cells(cells: np.ndarray, improved: np.ndarray, scans: list[ScanRecord], *, geometry: MapGeometry,
                      index: tuple[int, int], error_scale: float, limits: Limits) -> Problem | None:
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
    bx_i = (px // SCAN_BIN_M).astype(np.int64).tolist()
    by_i = (py // SCAN_BIN_M).astype(np.int64).tolist()
    for key, e in zip(zip(bx_i, by_i, strict=True), err.tolist(), strict=True):
        bins[key] = min(e, bins.get(key, math.inf))
    bx = np.array([(k[0] + 0.5) * SCAN_BIN_M for k in bins], dtype=np.float32)
    by = np.array([(k[1] + 0.5) * SCAN_BIN_M for k in bins], dtype=np.float32)
    berr = np.array(list(bins.values()))
    reach2 = (limits.sensor_reach_m + SCAN_BIN_M / math.sqrt(2)) ** 2
    best = np.full(count, np.inf)
    for start in range(0, len(berr), 64):  # bounded memory: 64 places x 7056 cells at a time
        sl = slice(start, start + 64)
        near = (cx[None, :] - bx[sl, None]) ** 2 + (cy[None, :] - by[sl, None]) ** 2 <= reach2
        best = np.minimum(best, np.where(near, berr[sl, None], np.inf).min(axis=0))
    if unseen := int(np.count_nonzero(~np.isfinite(best))):
        return Problem("cells_rle", f"{unseen} cells lie farther than {limits.sensor_reach_m:.3g} m from every "
                       "scan pose of the submission")
    claimed = decode_error(cells[iy, ix], error_scale=error_scale)
    slack = error_scale / MAX_LEVEL
    # The top level holds every error from emax up (encode_cells clips), so it claims no more than emax.
    if better := int(np.count_nonzero(claimed + slack < np.minimum(best, error_scale))):
        return Problem("cells_rle", f"{better} cells claim a smaller error than any scan that could have drawn "
                       "them")
    return None
