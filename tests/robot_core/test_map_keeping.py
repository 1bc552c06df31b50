"""How a robot keeps its maps: overlap merging, known ground, wider maps, what it sells."""

import numpy as np

from robot_core import rle
from robot_core.cells import UNMAPPED, encode_cells, is_free
from robot_core.geometry import Pose
from robot_core.local_map import LocalMap, MapGeometry, SensorReading
from robot_core.map_keeping import mark_disc_free, neighbourhood, overlay, submission_of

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
