"""Classified cells → footprint scan points through the camera model (thesis 4.2.3, 2.2.4)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agora.robot_core.geometry import Pose
from agora.robot_core.vision.camera import CameraModel
from agora.robot_core.vision.features import (
    FREE,
    OBSTACLE,
    UNCLASSIFIED,
    CellGrid,
    cell_labels,
)
from agora.robot_core.vision.to_scan import ScanProjector, scan_of_classes

CAMERA = CameraModel()
PROJECTOR = ScanProjector.create(CAMERA)
ROWS, COLS = PROJECTOR.grid.shape


def test_an_all_free_view_maps_one_free_point_per_cell_across_the_footprint():
    points, occupied = scan_of_classes(np.full((ROWS, COLS), FREE, np.uint8), PROJECTOR)
    assert points.shape == (ROWS * COLS, 2) and not occupied.any()
    assert 0.21 < points[:, 0].min() < 0.24 and 0.41 < points[:, 0].max() < 0.45
    bearing = np.arctan2(points[:, 1], points[:, 0] - CAMERA.forward_offset_m)
    # Symmetric about the heading; a little wider than hfov/2 at the near corners (the camera looks down).
    assert bearing.max() == pytest.approx(-bearing.min(), abs=0.01) and bearing.max() < 0.35
    # Nearer rows land nearer the robot: the bottom row of cells is the nearest floor.
    near = PROJECTOR.centres_m[-1, :, 0].mean()
    far = PROJECTOR.centres_m[0, :, 0].mean()
    assert near < far


def test_cells_beyond_the_first_obstacle_of_a_column_are_left_out_and_unclassified_ones_skipped():
    classes = np.full((ROWS, COLS), FREE, np.uint8)
    classes[:11, 4] = OBSTACLE           # column 4: an obstacle from row 10 up (rows grow toward the robot)
    classes[3, 4] = FREE                 # free-looking face cell beyond it: must not be mapped
    classes[15, 7] = UNCLASSIFIED        # a doubtful cell in column 7: left out, the column goes on
    points, occupied = scan_of_classes(classes, PROJECTOR)
    assert occupied.sum() == 1
    hit = points[occupied][0]
    np.testing.assert_allclose(hit, PROJECTOR.bottoms_m[10, 4], atol=1e-6)  # where the obstacle meets the floor
    in_col4 = np.isclose(points[:, None, :], PROJECTOR.centres_m[None, :, 4, :]).all(axis=-1)
    rows_mapped = sorted(np.flatnonzero(in_col4.any(axis=0)).tolist())
    assert rows_mapped == list(range(11, ROWS))       # only the free cells nearer than the obstacle
    assert len(points) == ROWS * COLS - 11 - 1 + 1    # 11 cells of column 4 and the doubtful one dropped, the hit added


def test_the_scan_of_true_cell_labels_agrees_with_the_floor_it_was_taken_of():
    from agora.sim.appearance import Scene
    from agora.sim.camera import LABEL_FREE, LABEL_OBSTACLE, render_frame
    from agora.sim.floors import Floor

    n = 100
    occupied = np.zeros((n, n), bool)
    occupied[:, 70:] = True                               # a wall across x >= 1.4 m
    floor = Floor(name="wall", occupied=occupied)
    pose = Pose(1.4 - 0.33, 1.0, 0.3)                     # the wall ~0.33 m ahead, seen at an angle
    frame = render_frame(Scene.create(floor, seed=1), pose, camera=CAMERA, tick=0, rng=np.random.default_rng(0))
    classes, _ = cell_labels(frame.labels, PROJECTOR.grid, free_label=LABEL_FREE, obstacle_label=LABEL_OBSTACLE)
    points, hit = scan_of_classes(classes, PROJECTOR)
    c, s = math.cos(pose.theta_rad), math.sin(pose.theta_rad)
    world_x = pose.x_m + points[:, 0] * c - points[:, 1] * s
    assert hit.sum() >= COLS - 2                          # nearly every column sees the wall
    assert np.abs(world_x[hit] - 1.4).max() < 0.03        # hits lie on the wall's foot, within a cell or so
    assert (world_x[~hit] < 1.4 + 0.005).all()            # nothing free is mapped beyond it


def test_a_grid_that_does_not_fit_the_camera_is_refused():
    with pytest.raises(ValueError, match="176 x 143"):
        ScanProjector.create(CAMERA, CellGrid(width_px=160, height_px=120))
    with pytest.raises(ValueError, match="shape"):
        scan_of_classes(np.zeros((3, 3), np.uint8), PROJECTOR)
