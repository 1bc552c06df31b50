"""Local maps, targets and sensor readings (2.2.4, table 2.1, 4.2.4)."""

import dataclasses
import math

import numpy as np
import pytest

from agora.robot_core.cells import UNMAPPED, encode_cells, error_level, is_free, is_occupied
from agora.robot_core.geometry import Pose
from agora.robot_core.local_map import LocalMap, MapGeometry, SensorReading, project_reading

GEO = MapGeometry()
EMAX = 20.0


def reading(pose: Pose, points, occupied, *, error: float = 2.0, scan_id: int = 0) -> SensorReading:
    return SensorReading(scan_id=scan_id, pose=pose, error_cells2=error,
                         points_robot_m=np.array(points, dtype=np.float32), occupied=np.array(occupied))


def test_default_geometry_matches_table_2_1():
    assert GEO.maps_per_axis == 16
    assert GEO.targets_per_axis == 6
    assert GEO.env_m == pytest.approx(10.08)
    assert GEO.origin_cells((15, 15)) == (420, 420)  # last map ends at the border
    assert GEO.contains((15, 0)) and not GEO.contains((16, 0)) and not GEO.contains((0, -1))


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [({"env_cells": 500}, "env_cells"), ({"local_cells": 70, "target_cells": 14}, "local_cells"),
     ({"target_cells": 15}, "target_cells"), ({"env_cells": 56}, "env_cells"), ({"step_cells": 0}, "step_cells")],
)
def test_geometry_validation_names_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        MapGeometry(**kwargs)


def test_index_keeps_a_step_margin_around_every_cell():
    top = GEO.maps_per_axis - 1
    step, side = GEO.step_cells, GEO.local_cells
    for ix in range(GEO.env_cells):
        x_m, _ = GEO.cell_centre_m(ix, 0)
        for iy in range(0, GEO.env_cells, 7):
            _, y_m = GEO.cell_centre_m(0, iy)
            i, j = GEO.index_for(x_m, y_m)
            for k, c in ((i, ix), (j, iy)):
                lo = k * step
                assert lo <= c < lo + side
                if 0 < k < top or step <= c < GEO.env_cells - step:
                    assert c - lo >= step and lo + side - 1 - c >= step, (ix, iy, i, j)
    assert GEO.index_for(-0.5, 11.0) == (0, top)  # clamped outside the environment


def test_slices_cell_and_target_coordinates_agree():
    world = np.arange(GEO.env_cells**2, dtype=np.int64).reshape(GEO.env_cells, GEO.env_cells)
    ix0, iy0 = GEO.origin_cells((3, 5))
    patch = world[GEO.slice_of((3, 5))]
    assert patch.shape == (84, 84) and patch[0, 0] == world[iy0, ix0] == 140 * 504 + 84
    assert GEO.target_origin_cells((3, 5), (2, 4)) == (84 + 28, 140 + 56)
    assert GEO.target_centre_m((3, 5), (2, 4)) == pytest.approx(((112 + 7) * 0.02, (196 + 7) * 0.02))
    assert GEO.cell_of(*GEO.cell_centre_m(123, 456)) == (123, 456)
    with pytest.raises(ValueError):
        GEO.target_origin_cells((3, 5), (6, 0))


def test_project_reading_through_pose():
    pose = Pose(1.01, 1.01, math.pi / 2)  # centre of cell (50, 50), facing +y
    ix, iy, occ = project_reading(reading(pose, [[0.1, 0.0], [0.0, 0.1], [0.2, -0.04]], [True, False, False]),
                                  cell_m=0.02)
    np.testing.assert_array_equal(ix, [50, 45, 52])  # ahead, left (-x), right (+x)
    np.testing.assert_array_equal(iy, [55, 50, 60])
    np.testing.assert_array_equal(occ, [True, False, False])


def test_integrate_draws_expected_cells_and_ignores_outside():
    pose = Pose(1.01, 1.01, 0.0)
    lm = LocalMap.empty(GEO, GEO.index_for(pose.x_m, pose.y_m))
    assert lm.index == (0, 0)
    scan = reading(pose, [[0.1, 0.0], [0.12, 0.0], [0.12, 0.0], [0.1, 0.02], [3.0, 0.0]],
                   [False, True, False, False, True], error=10.0)
    assert lm.integrate(scan, error_scale=EMAX) == 3  # (55,50) free, (56,50) occupied wins, (55,51) free
    assert lm.cell_value_at(1.11, 1.01) == 128 + 63
    assert lm.cell_value_at(1.13, 1.01) == 63
    assert lm.cell_value_at(1.11, 1.03) == 128 + 63
    assert lm.cell_value_at(4.01, 1.01) == UNMAPPED  # outside this local map, dropped
    assert np.count_nonzero(lm.grid != UNMAPPED) == 3
    np.testing.assert_array_equal(lm.base, UNMAPPED)
    # the same view with less error improves the cells; with more error it changes nothing
    assert lm.integrate(dataclasses.replace(scan, error_cells2=30.0), error_scale=EMAX) == 0
    assert lm.integrate(dataclasses.replace(scan, error_cells2=1.0), error_scale=EMAX) == 3
    assert lm.cell_value_at(1.11, 1.01) == 128 + 6
    assert len(lm.readings) == 3


def test_redraw_after_pose_correction_moves_cells():
    lm = LocalMap.empty(GEO, (0, 0))
    scan = reading(Pose(1.01, 1.01, 0.0), [[0.1, 0.0], [0.1, 0.02]], [True, True])
    lm.integrate(scan, error_scale=EMAX)
    assert is_occupied(lm.grid[50:52, 55]).all()
    corrected = dataclasses.replace(scan, pose=Pose(1.21, 0.81, 0.0), error_cells2=0.5)
    lm.redraw(error_scale=EMAX, readings=[corrected])
    assert lm.grid[50, 55] == UNMAPPED and lm.grid[51, 55] == UNMAPPED
    assert is_occupied(lm.grid[40:42, 65]).all() and (error_level(lm.grid[40:42, 65]) == 3).all()
    assert lm.readings == [corrected]
    assert np.count_nonzero(lm.grid != UNMAPPED) == 2


def test_rebase_keeps_own_readings_on_top_of_new_base():
    lm = LocalMap.empty(GEO, (1, 1))
    lm.integrate(reading(Pose(1.01, 1.01, 0.0), [[0.0, 0.0]], [True], error=1.0), error_scale=EMAX)
    synced = np.full((84, 84), UNMAPPED, dtype=np.uint8)
    synced[:, :] = encode_cells(False, 15.0, error_scale=EMAX)  # another robot mapped it all, worse
    lm.rebase(synced)
    assert lm.cell_value_at(1.01, 1.01) == 6  # own better obstacle survives
    assert is_free(lm.grid).sum() == 84 * 84 - 1
    np.testing.assert_array_equal(lm.base, synced)
    synced[0, 0] = 0
    assert lm.base[0, 0] != 0  # base is a copy
    with pytest.raises(ValueError, match="84x84"):
        lm.rebase(np.zeros((10, 10), dtype=np.uint8))


def test_target_stats_fraction_mapped_per_target():
    base = np.full((84, 84), UNMAPPED, dtype=np.uint8)
    base[0:14, 14:28] = 130            # target (ti=1, tj=0) fully mapped
    base[28:42, 70:84] = 5             # target (ti=5, tj=2) ...
    base[28:30, 70:80] = UNMAPPED      # ... less 20 cells: 176/196
    stats = LocalMap.from_base(GEO, (2, 2), base).target_stats()
    assert stats.shape == (6, 6)
    assert stats[0, 1] == 1.0
    assert stats[2, 5] == pytest.approx(176 / 196) and stats[2, 5] < 0.9
    assert stats.sum() == pytest.approx(1 + 176 / 196)
