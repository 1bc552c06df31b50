"""Training: grouping images by appearance and cells by class (thesis 4.2.3, eqs. 4.3, 4.4, table 4.1)."""

from __future__ import annotations

import numpy as np
import pytest

from agora.robot_core.vision.features import (
    UNCLASSIFIED,
    CellGrid,
    cell_features,
    cell_labels,
)
from agora.robot_core.vision.training import (
    TrainingImage,
    TrainingParams,
    agglomerate,
    distances,
    spread,
    train,
)
from tests.robot_core.vision import synth

GRID = CellGrid()


def training_images(seed: int, n: int, **kw) -> tuple[list[str], list[TrainingImage]]:
    lights, images = [], []
    for light, rgb, labels in synth.dataset(seed, n, **kw):
        classes, confident = cell_labels(labels, GRID, free_label=0, obstacle_label=1)
        lights.append(light)
        images.append(TrainingImage(cells=cell_features(rgb, GRID), classes=np.where(confident, classes, UNCLASSIFIED)))
    return lights, images


def test_distance_is_l1_normalised_by_spread():
    a = np.array([[0.0, 0.0], [2.0, 10.0]])
    sigma = np.array([1.0, 5.0])
    assert distances(a, a, sigma)[0, 1] == pytest.approx(2.0 + 2.0)
    assert spread(np.array([[1.0, 3.0], [1.0, 5.0]])).tolist() == [1.0, 1.0]  # a constant feature: 1, not 0


def test_grouping_merges_the_closest_points_first_and_counts_every_point():
    points = np.array([[0.0], [0.1], [5.0], [5.2], [20.0]])
    g = agglomerate(points, np.ones(1), n_groups=3, k_error=1.0)
    assert sorted(g.counts.tolist()) == [1, 2, 2]
    assert g.labels[0] == g.labels[1] and g.labels[2] == g.labels[3] and len(set(g.labels.tolist())) == 3
    means = sorted(g.means[:, 0].tolist())
    assert means == pytest.approx([0.05, 5.1, 20.0])
    assert sorted(g.errors.tolist()) == pytest.approx([0.0, 0.05, 0.1])


def test_the_scatter_penalty_keeps_a_loose_group_from_swallowing_its_neighbours():
    # 0..3 is a chain; without the penalty the chain merges into one group before 10 joins 10.9.
    points = np.array([[0.0], [1.0], [2.0], [3.0], [10.0], [10.9]])
    loose = agglomerate(points, np.ones(1), n_groups=2, k_error=0.0)
    tight = agglomerate(points, np.ones(1), n_groups=3, k_error=2.0)
    assert sorted(loose.counts.tolist()) == [2, 4]
    assert len({tight.labels[i] for i in range(4)}) == 2   # the chain stays split in two
    assert tight.labels[4] == tight.labels[5]


@pytest.mark.slow
def test_images_under_like_lighting_are_grouped_together_and_the_quality_table_says_so():
    lights, images = training_images(1, 10, horizons_px=(40, 80))
    model = train(images, TrainingParams(n_image_groups=2, n_cell_groups=8, max_cells=200))
    for g in range(2):
        members = {lights[i] for i in np.flatnonzero(model.image_labels == g)}
        assert len(members) == 1
    assert sorted(ig.images for ig in model.groups) == [10, 10]
    q = model.quality
    assert (q.own < q.other).all() and q.ratio.max() < 1.0
    table = q.table()
    assert "Distance to classified group" in table and "Ratio" in table
    for ig in model.groups:  # each lighting group learnt both classes
        assert 1 <= ig.free.shape[0] <= 8 and 1 <= ig.obstacle.shape[0] <= 8


def test_training_is_deterministic_and_refuses_too_little_data():
    _, images = training_images(3, 4)
    a = train(images, TrainingParams(n_image_groups=2, n_cell_groups=6, max_cells=100, seed=5))
    b = train(images, TrainingParams(n_image_groups=2, n_cell_groups=6, max_cells=100, seed=5))
    for ga, gb in zip(a.groups, b.groups, strict=True):
        np.testing.assert_array_equal(ga.free, gb.free)
        np.testing.assert_array_equal(ga.obstacle, gb.obstacle)
    with pytest.raises(ValueError, match="at least 2"):
        train(images[:1])


def test_features_that_tell_the_classes_apart_weigh_more():
    from agora.robot_core.vision.training import feature_weights

    rng = np.random.default_rng(0)
    free = rng.normal(0.0, 1.0, (200, 6))
    obstacle = rng.normal(0.0, 1.0, (200, 6))
    obstacle[:, 2] += 4.0                     # only intensity differs
    w = feature_weights(free, obstacle)
    assert w.mean() == pytest.approx(1.0)
    assert w[2] == w.max() and w[2] > 3 * np.delete(w, 2).max()
    assert (w > 0).all()                      # no feature is dropped outright
    assert feature_weights(free, obstacle[:1]).tolist() == [1.0] * 6  # one class missing: no weighting
