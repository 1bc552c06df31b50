"""Classified image cells → footprint scan points on the floor (thesis 4.2.3, 2.2.4).

The robot maps what the classifier says through the camera model, so that
everything downstream of a scan is the same as with the ideal footprint
sensor (``sim/footprint.py``): points in the robot frame (x forward, y left)
with an occupied flag.

Per image column, walking up from the bottom row (the nearest floor):

- free cells give a free point where the ray through the cell's centre meets
  the floor;
- the first obstacle cell gives one occupied point where the ray through the
  middle of its BOTTOM edge meets the floor: that edge is where the obstacle
  stands on the floor (the rays through its face would land behind it);
- every cell beyond the first obstacle is left out (hidden, or the obstacle's
  face);
- unclassified cells are left out and do not stop the walk (the thesis: they
  are "not incorporated into the robot's map").

Cells whose rays miss the floor are left out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agora.robot_core.vision.camera import CameraModel
from agora.robot_core.vision.classifier import ObstacleModel, classify
from agora.robot_core.vision.features import FREE, OBSTACLE, CellGrid


@dataclass(frozen=True)
class ScanProjector:
    """The floor points of every cell of a grid for one camera, computed once."""

    grid: CellGrid
    centres_m: np.ndarray
    """(rows, cols, 2) floor point of each cell's centre [m], robot frame (NaN: misses the floor)."""
    bottoms_m: np.ndarray
    """(rows, cols, 2) floor point of the middle of each cell's bottom edge [m]."""

    @classmethod
    def create(cls, camera: CameraModel, grid: CellGrid | None = None) -> ScanProjector:
        grid = grid or CellGrid(width_px=camera.width_px, height_px=camera.height_px)
        if (grid.width_px, grid.height_px) != (camera.width_px, camera.height_px):
            raise ValueError(f"the cell grid is for {grid.width_px} x {grid.height_px} px images, the camera "
                             f"gives {camera.width_px} x {camera.height_px}")
        u, v = grid.cell_centres_px()
        ub, vb = grid.cell_bottoms_px()
        return cls(grid=grid, centres_m=camera.ground_of_pixels(u, v), bottoms_m=camera.ground_of_pixels(ub, vb))


def scan_of_classes(classes: np.ndarray, projector: ScanProjector) -> tuple[np.ndarray, np.ndarray]:
    """(points_robot_m (N, 2) float32, occupied (N,) bool) from (rows, cols) cell classes."""
    classes = np.asarray(classes)
    if classes.shape != projector.grid.shape:
        raise ValueError(f"classes have shape {classes.shape}, the grid is {projector.grid.shape}")
    rows = classes.shape[0]
    row = np.arange(rows)[:, None]
    obstacle = classes == OBSTACLE
    # Row of the nearest obstacle in each column (rows grow downwards, toward the robot); -1 if none.
    first = np.where(obstacle.any(axis=0), rows - 1 - np.argmax(obstacle[::-1], axis=0), -1)
    free = (classes == FREE) & (row > first[None, :])
    hit = obstacle & (row == first[None, :])
    free &= np.isfinite(projector.centres_m).all(axis=-1)
    hit &= np.isfinite(projector.bottoms_m).all(axis=-1)
    points = np.concatenate([projector.centres_m[free], projector.bottoms_m[hit]]).astype(np.float32)
    occupied = np.concatenate([np.zeros(int(free.sum()), bool), np.ones(int(hit.sum()), bool)])
    return points, occupied


@dataclass(frozen=True)
class FrameToScan:
    """A robot's whole camera pipeline: classify a frame (eq. 4.5), then map its cells to scan points."""

    model: ObstacleModel
    projector: ScanProjector

    @classmethod
    def create(cls, model: ObstacleModel, camera: CameraModel) -> FrameToScan:
        if (model.grid.width_px, model.grid.height_px) != (camera.width_px, camera.height_px):
            raise ValueError(f"the obstacle model is for {model.grid.width_px} x {model.grid.height_px} px frames, "
                             f"the robot's camera gives {camera.width_px} x {camera.height_px}")
        return cls(model=model, projector=ScanProjector.create(camera, model.grid))

    def __call__(self, rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(classes (rows, cols), points_robot_m (N, 2), occupied (N,)) of one frame."""
        classes = classify(self.model, rgb).classes
        points, occupied = scan_of_classes(classes, self.projector)
        return classes, points, occupied
