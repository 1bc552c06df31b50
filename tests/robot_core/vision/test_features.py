"""Cell and image features (thesis 4.2.3, eqs. 4.1, 4.2)."""

from __future__ import annotations

import numpy as np
import pytest

from agora.robot_core.vision.features import (
    FREE,
    OBSTACLE,
    UNCLASSIFIED,
    CellGrid,
    cell_features,
    cell_labels,
    image_features,
    rgb_to_hsi,
)


def test_the_frame_holds_19_by_23_cells_of_9_by_6_pixels_with_the_bottom_rows_inside():
    grid = CellGrid()
    assert grid.shape == (23, 19)
    assert (grid.u0_px, grid.v0_px) == (2, 5)
    _, v_bottom = grid.cell_bottoms_px()
    assert v_bottom.max() == 142.5                       # the last pixel row's lower edge: the nearest floor
    u, v = grid.cell_centres_px()
    assert (u[0, 0], v[0, 0]) == (6.0, 7.5) and u[0, -1] == 168.0


@pytest.mark.parametrize("rgb, hsi", [
    ((255, 0, 0), (0.0, 255.0, 85.0)),          # pure red: hue 0, fully saturated
    ((0, 255, 0), (85.0, 255.0, 85.0)),         # green: a third of the way round
    ((0, 0, 255), (170.0, 255.0, 85.0)),        # blue: two thirds
    ((90, 90, 90), (None, 0.0, 90.0)),          # grey: no saturation, intensity the mean
])
def test_hsi_of_pure_colours(rgb, hsi):
    h, s, i = rgb_to_hsi(np.array(rgb, dtype=np.uint8))
    if hsi[0] is not None:
        assert h == pytest.approx(hsi[0], abs=0.01)
    assert s == pytest.approx(hsi[1], abs=0.01)
    assert i == pytest.approx(hsi[2], abs=0.01)


def test_a_flat_cell_has_no_texture_and_a_two_tone_cell_has_the_variance_of_its_halves():
    grid = CellGrid()
    rgb = np.full((143, 176, 3), 100, dtype=np.uint8)
    # The bottom-left cell: its top 3 pixel rows at 60, its bottom 3 at 140.
    v0, u0 = grid.v0_px + 22 * 6, grid.u0_px
    rgb[v0:v0 + 3, u0:u0 + 9] = 60
    rgb[v0 + 3:v0 + 6, u0:u0 + 9] = 140
    cells = cell_features(rgb, grid)
    assert cells.shape == (23, 19, 6)
    np.testing.assert_allclose(cells[0, 0], [cells[0, 0, 0], 0.0, 100.0, 0.0, 0.0, 0.0], atol=1e-3)
    two_tone = cells[22, 0]
    assert two_tone[2] == pytest.approx(100.0, abs=1e-3)          # mean intensity
    assert two_tone[5] == pytest.approx(40.0 ** 2, rel=1e-4)      # variance of intensity
    assert cells[22, 1, 5] == pytest.approx(0.0, abs=1e-3)        # its neighbour is flat


def test_image_features_are_the_means_then_the_spreads_across_cells():
    cells = np.zeros((2, 2, 6))
    cells[..., 2] = [[10, 20], [30, 40]]      # intensity varies across cells
    cells[..., 5] = [[1, 1], [3, 3]]          # texture of intensity varies too
    i = image_features(cells)
    assert i.shape == (12,)
    assert i[2] == 25.0 and i[5] == 2.0       # means
    assert i[8] == np.var([10, 20, 30, 40])   # variance of I across cells
    assert i[11] == 1.0                       # variance of var I across cells
    assert i[0] == i[6] == i[9] == 0.0


def test_cell_truth_is_the_pixel_majority_and_mixed_cells_are_not_confident():
    grid = CellGrid()
    labels = np.zeros((143, 176), dtype=np.uint8)
    labels[: grid.v0_px + 6 * 10] = 1            # rows 0..9 of cells are obstacle
    labels[grid.v0_px + 6 * 10: grid.v0_px + 6 * 10 + 2] = 1   # row 10: 2 of 6 pixel rows obstacle
    labels[:, :grid.u0_px + 9] = 3               # the first column of cells sees nothing
    classes, confident = cell_labels(labels, grid, free_label=0, obstacle_label=1)
    assert (classes[:10, 1:] == OBSTACLE).all() and confident[:10, 1:].all()
    assert (classes[10, 1:] == FREE).all() and not confident[10, 1:].any()
    assert (classes[11:, 1:] == FREE).all() and confident[11:, 1:].all()
    assert (classes[:, 0] == UNCLASSIFIED).all()


def test_bad_images_are_refused():
    with pytest.raises(ValueError, match="uint8"):
        cell_features(np.zeros((143, 176, 3), dtype=np.float32))
    with pytest.raises(ValueError, match="expects 176 x 143"):
        cell_features(np.zeros((100, 176, 3), dtype=np.uint8), CellGrid())
    with pytest.raises(ValueError, match="at least one cell"):
        image_features(np.zeros((2, 2, 6)), mask=np.zeros((2, 2), bool))
