"""The obstacle classifier of eq. 4.5 on held-out synthetic images (thesis 4.2.3, fig. 4.7)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from agora.robot_core.vision.classifier import ClassifierParams, classify, from_trained
from agora.robot_core.vision.features import FREE, OBSTACLE, UNCLASSIFIED, CellGrid, cell_labels
from agora.robot_core.vision.training import TrainingParams, train
from tests.robot_core.vision import synth
from tests.robot_core.vision.test_training import training_images

GRID = CellGrid()


@pytest.fixture(scope="module")
def model():
    _, images = training_images(11, 8)
    return from_trained(train(images, TrainingParams(n_image_groups=2, n_cell_groups=12, max_cells=300)), grid=GRID)


def outcomes(model, data, params=None):
    correct = unclassified = wrong = 0
    for _, rgb, labels in data:
        truth, confident = cell_labels(labels, GRID, free_label=0, obstacle_label=1)
        got = classify(model, rgb, params=params).classes
        correct += int(((got == truth) & confident).sum())
        unclassified += int(((got == UNCLASSIFIED) & confident).sum())
        wrong += int(((got != truth) & (got != UNCLASSIFIED) & confident).sum())
    return correct, unclassified, wrong


def test_held_out_images_under_both_lights_are_classified_correctly(model):
    held_out = synth.dataset(99, 6)   # other seeds: other horizons, blocks and noise
    correct, unclassified, wrong = outcomes(model, held_out)
    total = correct + unclassified + wrong
    assert correct / total > 0.97
    assert wrong / total < 0.01


def test_the_nearest_lighting_group_is_the_one_the_image_was_taken_under(model):
    rng = np.random.default_rng(4)
    dim_rgb, _ = synth.image(rng, "dim", horizon_px=60)
    bright_rgb, _ = synth.image(rng, "bright", horizon_px=60)
    assert classify(model, dim_rgb).groups[0] != classify(model, bright_rgb).groups[0]


def test_a_cell_unlike_both_classes_by_less_than_the_margin_is_left_unclassified(model):
    rng = np.random.default_rng(5)
    rgb, labels = synth.image(rng, "bright", horizon_px=60)
    # A cell halfway between floor and obstacle: mix the two textures pixel by pixel.
    blend = rgb.copy()
    v0, u0 = GRID.v0_px + 12 * 6, GRID.u0_px + 9 * 9
    floor = blend[v0 + 20:v0 + 26, u0:u0 + 9].astype(int)
    wall = blend[v0 - 40:v0 - 34, u0:u0 + 9].astype(int)
    blend[v0:v0 + 6, u0:u0 + 9] = ((floor + wall) // 2).astype(np.uint8)
    strict = dataclasses.replace(model.params, confidence=50.0)
    assert (classify(model, rgb, params=strict).classes == UNCLASSIFIED).mean() > \
        (classify(model, rgb).classes == UNCLASSIFIED).mean()
    margin = classify(model, blend).margin[12, 9]
    sure = np.abs(classify(model, rgb).margin[12, 9])
    assert abs(margin) < sure  # the blended cell is less certain than the clean one


def test_weights_and_margin_are_checked():
    with pytest.raises(ValueError, match="wc"):
        ClassifierParams(wc=0.0)
    with pytest.raises(ValueError, match="k_nearest"):
        ClassifierParams(k_nearest=0)
    with pytest.raises(ValueError, match="confidence"):
        ClassifierParams(confidence=-1.0)


def test_each_class_is_compared_in_the_nearest_lighting_groups_that_hold_it():
    from agora.robot_core.vision.classifier import ObstacleModel
    from agora.robot_core.vision.features import cell_features, image_features

    rng = np.random.default_rng(8)
    rgb, _ = synth.image(rng, "bright", horizon_px=60)
    cells = cell_features(rgb, GRID)
    wall_cell, floor_cell = cells[2, 5].astype(np.float64), cells[20, 5].astype(np.float64)
    image = image_features(cells)
    # Group 0 looks exactly like this image but only ever saw floor; group 1 is far off and saw the wall.
    model = ObstacleModel(
        grid=GRID, image_sigma=np.ones(12), group_descriptions=np.stack([image, image + 50.0]),
        group_images=np.array([1, 1]), cell_sigma=np.ones((2, 6)), cell_weight=np.ones((2, 6)),
        prototypes=np.stack([floor_cell, wall_cell]).astype(np.float32), prototype_group=np.array([0, 1]),
        prototype_class=np.array([FREE, OBSTACLE], np.uint8), prototype_counts=np.array([10, 10]),
        params=ClassifierParams(k_nearest=1, wi=0.0, confidence=0.5))
    got = classify(model, rgb)
    assert set(got.groups.tolist()) == {0, 1}          # group 1 is the nearest one that holds obstacles
    assert got.classes[2, 5] == OBSTACLE and got.classes[20, 5] == FREE
