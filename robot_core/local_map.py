"""Grid-aligned local maps, exploration targets and sensor readings (thesis 2.2.4, table 2.1).

The environment (504x504 cells of 0.02 m) is covered by local maps of 84x84
cells laid on a grid of step 28 cells, so neighbouring maps overlap by 1/3. A
robot uses the local map whose central 28x28 block holds it, which keeps it at
least 28 cells (0.56 m) from the map's edge. Each local map is divided into
6x6 local-area exploration targets of 14x14 cells (4.2.4).

A robot keeps the sensor readings it drew into its current local map, so the
map can be redrawn when the poses of those readings are corrected (e.g. on
closing a loop on an artificial landmark) before it is submitted.

Index conventions: a local map index is ``(i, j)``, i along x and j along y; a
target is ``(ti, tj)`` likewise; grids are indexed ``[iy, ix]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from agora.robot_core.cells import UNMAPPED, encode_cells, is_mapped, merge_cells
from agora.robot_core.geometry import Pose
from agora.schemas import defaults


@dataclass(frozen=True)
class MapGeometry:
    """Sizes of the environment, local maps and exploration targets [cells]."""

    env_cells: int = defaults.ENV_CELLS
    """Side of the square environment [cells]."""
    local_cells: int = defaults.LOCAL_CELLS
    """Side of a local map [cells]."""
    step_cells: int = defaults.STEP_CELLS
    """Spacing of the local-map grid [cells]; also the margin kept around the robot."""
    target_cells: int = defaults.TARGET_CELLS
    """Side of a local-area exploration target [cells]."""
    cell_m: float = defaults.CELL_M
    """Side of one cell [m]."""

    def __post_init__(self) -> None:
        for name in ("env_cells", "local_cells", "step_cells", "target_cells"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if not self.cell_m > 0:
            raise ValueError(f"cell_m must be > 0, got {self.cell_m}")
        if self.env_cells % self.step_cells:
            raise ValueError(f"env_cells ({self.env_cells}) must be a multiple of step_cells ({self.step_cells})")
        if self.local_cells % self.step_cells:
            raise ValueError(f"local_cells ({self.local_cells}) must be a multiple of step_cells ({self.step_cells})")
        if self.local_cells % self.target_cells:
            raise ValueError(f"local_cells ({self.local_cells}) must be a multiple of "
                             f"target_cells ({self.target_cells})")
        if self.env_cells < self.local_cells:
            raise ValueError(f"env_cells ({self.env_cells}) must be >= local_cells ({self.local_cells})")

    @property
    def maps_per_axis(self) -> int:
        """Number of local maps along each axis of the environment."""
        return (self.env_cells - self.local_cells) // self.step_cells + 1

    @property
    def targets_per_axis(self) -> int:
        """Number of exploration targets along each axis of a local map."""
        return self.local_cells // self.target_cells

    @property
    def env_m(self) -> float:
        """Side of the environment [m]."""
        return self.env_cells * self.cell_m

    def cell_of(self, x_m: float, y_m: float) -> tuple[int, int]:
        """Global cell ``(ix, iy)`` holding the world point (x_m, y_m)."""
        return (math.floor(x_m / self.cell_m), math.floor(y_m / self.cell_m))

    def cell_centre_m(self, ix: int, iy: int) -> tuple[float, float]:
        """World position [m] of the centre of global cell (ix, iy)."""
        return ((ix + 0.5) * self.cell_m, (iy + 0.5) * self.cell_m)

    def index_for(self, x_m: float, y_m: float) -> tuple[int, int]:
        """Index (i, j) of the local map whose central step×step block holds the point.

        Clamped at the environment border, where no map has the point in its centre.
        """
        ix, iy = self.cell_of(x_m, y_m)
        top = self.maps_per_axis - 1
        i = min(max(ix // self.step_cells - 1, 0), top)
        j = min(max(iy // self.step_cells - 1, 0), top)
        return (i, j)

    def contains(self, index: tuple[int, int]) -> bool:
        """True if index names a local map of this environment."""
        i, j = index
        return 0 <= i < self.maps_per_axis and 0 <= j < self.maps_per_axis

    def _check(self, index: tuple[int, int]) -> None:
        if not self.contains(index):
            raise ValueError(f"local map index {index} outside 0..{self.maps_per_axis - 1}")

    def origin_cells(self, index: tuple[int, int]) -> tuple[int, int]:
        """Global cell ``(ix0, iy0)`` of the local map's corner (its cell [0, 0])."""
        self._check(index)
        return (index[0] * self.step_cells, index[1] * self.step_cells)

    def slice_of(self, index: tuple[int, int]) -> tuple[slice, slice]:
        """``(iy-slice, ix-slice)`` selecting the local map from a global grid."""
        ix0, iy0 = self.origin_cells(index)
        return (slice(iy0, iy0 + self.local_cells), slice(ix0, ix0 + self.local_cells))

    def target_origin_cells(self, index: tuple[int, int], target: tuple[int, int]) -> tuple[int, int]:
        """Global cell ``(ix0, iy0)`` of the corner of target (ti, tj) in local map index."""
        ti, tj = target
        n = self.targets_per_axis
        if not (0 <= ti < n and 0 <= tj < n):
            raise ValueError(f"target {target} outside 0..{n - 1}")
        ix0, iy0 = self.origin_cells(index)
        return (ix0 + ti * self.target_cells, iy0 + tj * self.target_cells)

    def target_centre_m(self, index: tuple[int, int], target: tuple[int, int]) -> tuple[float, float]:
        """World position [m] of the centre of target (ti, tj) in local map index."""
        ix0, iy0 = self.target_origin_cells(index, target)
        half = self.target_cells / 2
        return ((ix0 + half) * self.cell_m, (iy0 + half) * self.cell_m)


@dataclass(frozen=True)
class SensorReading:
    """What one capture saw, in the robot frame, with the estimated pose it was taken from."""

    scan_id: int
    """Sequence number of the capture."""
    pose: Pose
    """ESTIMATED pose at capture time (replace it to correct the reading)."""
    error_cells2: float
    """Error magnitude of that pose estimate [cells²]."""
    points_robot_m: np.ndarray
    """(N, 2) float32 points in the robot frame [m], x forward, y left."""
    occupied: np.ndarray
    """(N,) bool, True where the point is an obstacle, False where free floor."""

    def __post_init__(self) -> None:
        points = np.asarray(self.points_robot_m, dtype=np.float32).reshape(-1, 2)
        occupied = np.asarray(self.occupied, dtype=bool).reshape(-1)
        if points.shape[0] != occupied.shape[0]:
            raise ValueError(
                f"points_robot_m has {points.shape[0]} points but occupied has {occupied.shape[0]}"
            )
        object.__setattr__(self, "points_robot_m", points)
        object.__setattr__(self, "occupied", occupied)


def project_reading(reading: SensorReading, *, cell_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Global cells ``(ix, iy, occupied)`` of each point, seen through the reading's pose.

    cell_m: side of one cell [m]. ix and iy are int64 arrays.
    """
    pose = reading.pose
    points = reading.points_robot_m.astype(np.float64)
    cos_t, sin_t = math.cos(pose.theta_rad), math.sin(pose.theta_rad)
    x_m = pose.x_m + points[:, 0] * cos_t - points[:, 1] * sin_t
    y_m = pose.y_m + points[:, 0] * sin_t + points[:, 1] * cos_t
    ix = np.floor(x_m / cell_m).astype(np.int64)
    iy = np.floor(y_m / cell_m).astype(np.int64)
    return ix, iy, reading.occupied.copy()


@dataclass(eq=False)
class LocalMap:
    """A robot's working local map: the synced base plus its own readings drawn on top."""

    geometry: MapGeometry
    index: tuple[int, int]
    base: np.ndarray
    """uint8 local_cells×local_cells, the map as last synced from the aggregator."""
    grid: np.ndarray
    """uint8 local_cells×local_cells, base with this robot's readings merged in."""
    readings: list[SensorReading] = field(default_factory=list)
    _error_scale: float | None = field(default=None, init=False, repr=False)

    @classmethod
    def empty(cls, geometry: MapGeometry, index: tuple[int, int]) -> LocalMap:
        """An all-UNMAPPED local map at index."""
        base = np.full((geometry.local_cells,) * 2, UNMAPPED, dtype=np.uint8)
        return cls.from_base(geometry, index, base)

    @classmethod
    def from_base(cls, geometry: MapGeometry, index: tuple[int, int], base: np.ndarray) -> LocalMap:
        """A local map at index starting from a synced base (copied)."""
        geometry.origin_cells(index)  # validates the index
        base = cls._checked_base(geometry, base)
        return cls(geometry=geometry, index=(index[0], index[1]), base=base, grid=base.copy())

    @staticmethod
    def _checked_base(geometry: MapGeometry, base: np.ndarray) -> np.ndarray:
        arr = np.asarray(base)
        side = geometry.local_cells
        if arr.shape != (side, side) or arr.dtype != np.uint8:
            raise ValueError(f"base must be uint8 {side}x{side}, got {arr.dtype} {arr.shape}")
        return arr.copy()

    def _draw(self, reading: SensorReading, error_scale: float) -> int:
        ix, iy, occupied = project_reading(reading, cell_m=self.geometry.cell_m)
        ix0, iy0 = self.geometry.origin_cells(self.index)
        lx, ly = ix - ix0, iy - iy0
        side = self.geometry.local_cells
        inside = (lx >= 0) & (lx < side) & (ly >= 0) & (ly < side)
        lx, ly, occupied = lx[inside], ly[inside], occupied[inside]
        incoming = np.full((side, side), UNMAPPED, dtype=np.uint8)
        # Free first, then occupied: where one capture saw both in a cell, the
        # obstacle wins, which is the safe choice for obstacle avoidance.
        free_value = encode_cells(False, reading.error_cells2, error_scale=error_scale)
        occ_value = encode_cells(True, reading.error_cells2, error_scale=error_scale)
        incoming[ly[~occupied], lx[~occupied]] = free_value
        incoming[ly[occupied], lx[occupied]] = occ_value
        merged, _ = merge_cells(self.grid, incoming)
        changed = int(np.count_nonzero(merged != self.grid))
        self.grid = merged
        return changed

    def integrate(self, reading: SensorReading, *, error_scale: float) -> int:
        """Append reading and draw it into grid; returns how many cells changed.

        error_scale: the error [cells²] mapped to the top cell level (emax).
        Points outside this local map are ignored.
        """
        self.readings.append(reading)
        self._error_scale = error_scale
        return self._draw(reading, error_scale)

    def redraw(self, *, error_scale: float, readings: list[SensorReading] | None = None) -> None:
        """Rebuild grid as base with readings drawn on top, in order.

        readings: default the stored ones. If given (typically the stored readings
        with corrected poses), they replace the stored list, so a later rebase or
        redraw uses them too.
        """
        if readings is not None:
            self.readings = list(readings)
        self._error_scale = error_scale
        self.grid = self.base.copy()
        for reading in self.readings:
            self._draw(reading, error_scale)

    def rebase(self, base: np.ndarray, *, error_scale: float | None = None) -> None:
        """Take a newly synced base and redraw the stored readings on top.

        error_scale: default the one last used to draw readings here.
        """
        self.base = self._checked_base(self.geometry, base)
        scale = error_scale if error_scale is not None else self._error_scale
        if scale is None:
            if self.readings:
                raise ValueError("error_scale is needed to redraw readings")
            self.grid = self.base.copy()
            return
        self.redraw(error_scale=scale)

    def cell_value_at(self, x_m: float, y_m: float) -> int:
        """The grid value of the cell holding world point (x_m, y_m); UNMAPPED outside this map."""
        ix, iy = self.geometry.cell_of(x_m, y_m)
        ix0, iy0 = self.geometry.origin_cells(self.index)
        lx, ly = ix - ix0, iy - iy0
        side = self.geometry.local_cells
        if 0 <= lx < side and 0 <= ly < side:
            return int(self.grid[ly, lx])
        return UNMAPPED

    def target_stats(self) -> np.ndarray:
        """Fraction of mapped cells in each exploration target, indexed ``[tj, ti]`` (4.2.4).

        Shape (targets_per_axis, targets_per_axis); a target counts as explored at 0.9.
        """
        n, t = self.geometry.targets_per_axis, self.geometry.target_cells
        mapped = is_mapped(self.grid).reshape(n, t, n, t)
        fractions: np.ndarray = mapped.mean(axis=(1, 3))
        return fractions
