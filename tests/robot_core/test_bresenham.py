"""Bresenham lines and free-path checks (2.2.4)."""

import numpy as np
import pytest

from agora.robot_core.bresenham import line_cells, path_is_free
from agora.robot_core.cells import UNMAPPED


def grid(text: str) -> np.ndarray:
    """'.' free, '#' occupied, '?' unmapped; the first text row is the top (largest iy)."""
    rows = [row.strip() for row in text.strip().splitlines()]
    table = {".": 130, "#": 2, "?": UNMAPPED}
    return np.array([[table[ch] for ch in row] for row in rows[::-1]], dtype=np.uint8)


def test_known_line():
    np.testing.assert_array_equal(
        line_cells(0, 0, 5, 2), [[0, 0], [1, 0], [2, 1], [3, 1], [4, 2], [5, 2]]
    )
    np.testing.assert_array_equal(line_cells(3, 4, 3, 4), [[3, 4]])
    np.testing.assert_array_equal(line_cells(2, 1, 2, -2), [[2, 1], [2, 0], [2, -1], [2, -2]])


@pytest.mark.parametrize(
    "end", [(7, 3), (3, 7), (-3, 7), (-7, 3), (-7, -3), (-3, -7), (3, -7), (7, -3), (5, 5), (-5, 5), (0, -6), (-6, 0)]
)
def test_lines_in_every_octant(end):
    x0, y0 = 10, -4
    x1, y1 = x0 + end[0], y0 + end[1]
    cells = line_cells(x0, y0, x1, y1)
    assert tuple(cells[0]) == (x0, y0) and tuple(cells[-1]) == (x1, y1)
    assert len(cells) == max(abs(end[0]), abs(end[1])) + 1
    steps = np.abs(np.diff(cells, axis=0))
    assert steps.max() == 1 and (steps.max(axis=1) == 1).all()  # 8-connected, no repeats
    # every cell is within half a cell of the ideal line, measured along the minor axis
    major = 0 if abs(end[0]) >= abs(end[1]) else 1
    t = (cells[:, major] - (x0, y0)[major]) / end[major]
    ideal = np.array([x0, y0])[1 - major] + t * end[1 - major]
    assert np.all(np.abs(cells[:, 1 - major] - ideal) <= 0.5)


FLOOR = grid("""
    ..........
    ..........
    ....#.....
    ....#.....
    ..........
    ???.......
""")


def test_path_is_free_around_an_obstacle():
    assert path_is_free(FLOOR, (0, 4), (9, 4))                 # row iy=4 is clear
    assert not path_is_free(FLOOR, (0, 3), (9, 3))             # row iy=3 hits the wall at ix=4
    assert not path_is_free(FLOOR, (1, 1), (8, 4))             # diagonal clips it
    assert path_is_free(FLOOR, (9, 0), (9, 5))
    assert not path_is_free(FLOOR, (0, 0), (5, 0))             # unmapped is not free
    assert not path_is_free(FLOOR, (0, 4), (9, 4), radius_cells=1)   # band touches the wall
    assert path_is_free(FLOOR, (7, 1), (7, 4), radius_cells=1)
    assert not path_is_free(FLOOR, (8, 1), (8, 4), radius_cells=2)   # band leaves the grid
    assert not path_is_free(FLOOR, (5, 5), (12, 5))            # end outside the grid
