"""How a robot keeps its maps: overlap merging, known ground, wider maps, what it sells, and
the copies it plans on (the ground it drove over, the obstacles it bumped into)."""

import numpy as np

from agora.robot_core import rle
from agora.robot_core.cells import UNMAPPED, encode_cells, is_free, is_occupied
from agora.robot_core.geometry import Pose
from agora.robot_core.local_map import LocalMap, MapGeometry, SensorReading
from agora.robot_core.map_keeping import (
    mark_disc_free,
    mark_path_free,
    neighbourhood,
    overlay,
    submission_of,
    with_bumps,
)

GEOMETRY = MapGeometry(env_cells=504)
FREE = int(encode_cells(False, 1.0, error_scale=40.0))


def test_overlay_merges_only_the_overlap():
    dest = np.full((84, 84), UNMAPPED, dtype=np.uint8)
    src = np.full((84, 84), FREE, dtype=np.uint8)
    overlay(dest, (28, 28), src, (56, 28))  # src starts 28 cells to the right
    assert (dest[:, 28:] == FREE).all() and (dest[:, :28] == UNMAPPED).all()
    untouched = np.full((84, 84), UNMAPPED, dtype=np.uint8)
    overlay(untouched, (0, 0), src, (200, 200))
    assert (untouched == UNMAPPED).all()


def test_the_start_disc_is_known_free_and_survives_a_redraw():
    local = LocalMap.empty(GEOMETRY, (5, 5))
    centre = ((5 * 28 + 42) * 0.02, (5 * 28 + 42) * 0.02)
    mark_disc_free(local, centre, radius_m=0.08, error_scale=40.0)
    assert int(is_free(local.grid).sum()) == int(is_free(local.base).sum()) > 40
    assert is_free(local.cell_value_at(*centre)) and not is_free(local.cell_value_at(centre[0] + 0.2, centre[1]))
    local.redraw(error_scale=40.0)
    assert is_free(local.cell_value_at(*centre))


def test_neighbourhood_is_centred_and_clamped():
    wide, index = neighbourhood(GEOMETRY, (7, 7), maps=9)
    assert wide.local_cells == 252 and index == (4, 4)
    ox, _ = wide.origin_cells(index)
    assert ox <= 7 * 28 and 7 * 28 + 84 <= ox + 252  # the local map lies inside
    assert neighbourhood(GEOMETRY, (0, 15), maps=9)[1] == (0, wide.maps_per_axis - 1)


def test_only_scans_within_emax_are_sold():
    local = LocalMap.empty(GEOMETRY, (5, 5))
    points = np.array([[0.3, 0.0], [0.3, 0.02]], dtype=np.float32)
    base_x = (5 * 28 + 30.5) * 0.02  # a cell centre: the two points fall in two cells
    good = SensorReading(scan_id=1, pose=Pose(base_x, base_x, 0.0), error_cells2=5.0, points_robot_m=points,
                         occupied=np.array([False, False]))
    bad = SensorReading(scan_id=2, pose=Pose(base_x, base_x + 0.3, 0.0), error_cells2=50.0, points_robot_m=points,
                        occupied=np.array([False, False]))
    local.integrate(good, error_scale=40.0)
    local.integrate(bad, error_scale=40.0)
    sub = submission_of(local, rid="r1", seq=3, emax=40.0)
    assert sub is not None and [s.scan_id for s in sub.scans] == [1] and sub.seq == 3
    cells = rle.decompress(sub.cells_rle, shape=(84, 84))
    assert int(is_free(cells).sum()) == 2
    only_bad = LocalMap.empty(GEOMETRY, (5, 5))
    only_bad.integrate(bad, error_scale=40.0)
    assert submission_of(only_bad, rid="r1", seq=0, emax=40.0) is None


def _local_with(cells: dict[tuple[int, int], int]) -> LocalMap:
    grid = np.full((84, 84), UNMAPPED, dtype=np.uint8)
    for (lx, ly), value in cells.items():
        grid[ly, lx] = value
    return LocalMap.from_base(GEOMETRY, (5, 5), grid)


def _at(local: LocalMap, lx: int, ly: int) -> tuple[float, float]:
    ox, oy = GEOMETRY.origin_cells(local.index)
    return ((ox + lx + 0.5) * 0.02, (oy + ly + 0.5) * 0.02)


def test_the_ground_driven_over_is_free_for_planning_but_not_for_sale():
    occupied = int(encode_cells(True, 1.0, error_scale=40.0))
    # A wall cell under the path (the map's error put it there), one just beside the body, one far off.
    local = _local_with({(40, 20): occupied, (40, 28): occupied, (40, 50): occupied})
    path = [_at(local, 20, 20), _at(local, 60, 20)]
    mark_path_free(local, path, radius_m=0.08, margin_m=0.1)
    assert is_free(local.grid[20, 20:61]).all()  # along the path, the wall cell under it included
    assert is_free(local.grid[20 + 4, 40]) and is_free(local.grid[20 + 8, 30])  # body, then unmapped margin
    assert local.grid[28, 40] == occupied  # a wall seen beside the body stays: only unmapped ground is assumed
    assert local.grid[50, 40] == occupied and local.grid[60, 20] == UNMAPPED  # beyond the margin: as it was
    assert not is_free(local.base[20, 30])  # what the robot would sell is untouched


def test_bumps_are_obstacles_on_a_copy_to_decide_on():
    local = LocalMap.from_base(GEOMETRY, (5, 5), np.full((84, 84), FREE, dtype=np.uint8))
    bump = _at(local, 42, 42)
    view = with_bumps(local, [bump], radius_m=0.04)
    assert is_occupied(view.cell_value_at(*bump)) and not is_occupied(view.cell_value_at(bump[0] + 0.1, bump[1]))
    assert is_free(local.cell_value_at(*bump))  # the robot's own map keeps what the camera saw
