"""Training the appearance model of the obstacle classifier (thesis 4.2.3, eqs. 4.3 and 4.4, table 4.1).

1. Images are grouped by appearance (lighting conditions). The distance between
   two images is the normalised L1 distance of eq. 4.3,
   ``sim(a, b) = sum_f |a_f - b_f| / sigma_f``, sigma_f the standard deviation
   of feature f over all training images. Every pair starts in a queue; the
   closest pair is merged into a group described by the mean of its images;
   distances involving a merged group are recomputed with the scatter penalty
   of eq. 4.4, ``sim(g, h) = sum_f |g_f - h_f| / sigma_f + k e_g + k e_h``,
   e the group error (mean distance of its members to its description); this
   repeats until the wanted number of groups is left.
2. Within each image group, the cells of each class (free, obstacle) are
   grouped the same way in the 6-dimensional cell space, normalised by the
   standard deviation of each feature over that class's cells in that image
   group, into the appearances that class takes on.
3. Per image group, a weight per cell feature says how well it tells the
   classes apart (the thesis: "allow the training system to determine how good
   each of these features is at distinguishing between objects"): the Fisher
   ratio |mean_free - mean_obstacle| / (sd_free + sd_obstacle), scaled to a
   mean of 1 and floored at 0.05 so no feature is ignored outright.
4. Quality (table 4.1): for every training image, the distance to its own group
   and to the nearest other group, and their ratio.

Choices where the thesis is vague, stated here:

- The "sorted queue" is kept as a distance matrix with a cached minimum per
  row, which pops the same pairs in the same order (ties: lowest indices).
- Cells of a class within an image group are subsampled (seeded) to at most
  ``max_cells`` before grouping, so training takes seconds; cell groups
  of fewer than ``min_cell_group`` members are dropped as outliers.
- A feature with zero spread is normalised by 1 rather than divided by zero.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from agora.robot_core.vision.features import FREE, N_CELL_FEATURES, OBSTACLE, image_features


@dataclass(frozen=True)
class Groups:
    """The result of one agglomerative grouping."""

    labels: np.ndarray
    """(n,) group index of every point."""
    means: np.ndarray
    """(g, d) description of each group: the mean of its members."""
    errors: np.ndarray
    """(g,) mean normalised distance of a group's members to its description."""
    counts: np.ndarray
    """(g,) members per group."""


def spread(points: np.ndarray) -> np.ndarray:
    """Per-feature standard deviation, 1 where a feature does not vary."""
    sigma = np.asarray(points, dtype=np.float64).std(axis=0)
    return np.where(sigma > 1e-9, sigma, 1.0)


def distances(a: np.ndarray, b: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """Eq. 4.3 between every row of a (n, d) and b (m, d): (n, m), a block of rows at a time."""
    a = np.asarray(a, dtype=np.float64) / sigma
    b = np.asarray(b, dtype=np.float64) / sigma
    out = np.empty((a.shape[0], b.shape[0]))
    rows = max(1, 2_000_000 // max(1, b.shape[0] * a.shape[1]))
    for i in range(0, a.shape[0], rows):
        out[i:i + rows] = np.abs(a[i:i + rows, None, :] - b[None, :, :]).sum(axis=-1)
    return out


def agglomerate(points: np.ndarray, sigma: np.ndarray, *, n_groups: int, k_error: float) -> Groups:
    """Group points by repeatedly merging the closest pair (eqs. 4.3, 4.4)."""
    x = np.asarray(points, dtype=np.float64)
    n = x.shape[0]
    if n == 0:
        raise ValueError("nothing to group")
    if n_groups < 1:
        raise ValueError(f"n_groups must be at least 1, got {n_groups}")
    sigma = np.asarray(sigma, dtype=np.float64)
    sums = x.copy()
    counts = np.ones(n, dtype=np.int64)
    errors = np.zeros(n)
    members: list[list[int]] = [[i] for i in range(n)]
    active = np.ones(n, dtype=bool)
    d = distances(x, x, sigma)
    np.fill_diagonal(d, np.inf)
    row_min = d.min(axis=1)
    row_arg = d.argmin(axis=1)
    left = n
    while left > n_groups:
        i = int(np.argmin(row_min))
        j = int(row_arg[i])
        i, j = min(i, j), max(i, j)
        # Merge j into i.
        members[i] += members[j]
        members[j] = []
        sums[i] += sums[j]
        counts[i] += counts[j]
        mean_i = sums[i] / counts[i]
        errors[i] = float((np.abs(x[members[i]] - mean_i) / sigma).sum(axis=1).mean())
        active[j] = False
        left -= 1
        d[j, :] = np.inf
        d[:, j] = np.inf
        row_min[j] = np.inf
        idx = np.flatnonzero(active)
        means = sums[idx] / counts[idx, None]
        new = (np.abs(means - mean_i) / sigma).sum(axis=1) + k_error * (errors[idx] + errors[i])
        new[idx == i] = np.inf
        d[i, idx] = new
        d[idx, i] = new
        row_min[i] = d[i].min()
        row_arg[i] = int(d[i].argmin())
        stale = idx[(row_arg[idx] == i) | (row_arg[idx] == j)]
        stale = stale[stale != i]
        if stale.size:
            row_min[stale] = d[stale].min(axis=1)
            row_arg[stale] = d[stale].argmin(axis=1)
        closer = idx[(new < row_min[idx]) & (idx != i)]
        row_min[closer] = new[np.searchsorted(idx, closer)]
        row_arg[closer] = i
    keep = np.flatnonzero(active)
    labels = np.empty(n, dtype=np.int64)
    for g, root in enumerate(keep):
        labels[members[root]] = g
    return Groups(labels=labels, means=sums[keep] / counts[keep, None], errors=errors[keep].copy(),
                  counts=counts[keep].copy())


@dataclass(frozen=True)
class TrainingImage:
    """One labelled training image, as features."""

    cells: np.ndarray
    """(rows, cols, 6) cell features (eq. 4.1)."""
    classes: np.ndarray
    """(rows, cols) FREE, OBSTACLE, or anything else for cells not to learn from."""

    @property
    def descriptor(self) -> np.ndarray:
        return image_features(self.cells)


@dataclass(frozen=True)
class TrainingParams:
    n_image_groups: int = 48
    """Lighting conditions (image appearances) to find (fewer if there are fewer images)."""
    n_cell_groups: int = 32
    """Appearances per class and image group (the thesis's model has 32)."""
    k_error: float = 1.0
    """Error coefficient k of eq. 4.4."""
    max_cells: int = 600
    """Cells per class and image group to group, at most (seeded subsample)."""
    min_cell_group: int = 2
    """Cell groups with fewer members are dropped as outliers."""
    seed: int = 0


@dataclass(frozen=True)
class ImageGroup:
    """One lighting condition and the appearances of each class under it."""

    description: np.ndarray
    """(12,) mean image descriptor."""
    images: int
    error: float
    cell_sigma: np.ndarray
    """(6,) spread of the cell features over this group's cells (both classes), for classification."""
    cell_weight: np.ndarray
    """(6,) how well each cell feature separates the classes in this group (mean 1)."""
    free: np.ndarray
    """(n, 6) appearances of free floor."""
    free_counts: np.ndarray
    obstacle: np.ndarray
    """(m, 6) appearances of obstacles."""
    obstacle_counts: np.ndarray


@dataclass(frozen=True)
class Quality:
    """Table 4.1: per training image, distance to its own group and to the closest other."""

    own: np.ndarray
    other: np.ndarray

    @property
    def ratio(self) -> np.ndarray:
        ratio: np.ndarray = self.own / np.where(self.other > 0, self.other, np.inf)
        return ratio

    def table(self) -> str:
        rows = [("Distance to classified group", self.own), ("Distance to closest other group", self.other),
                ("Ratio", self.ratio)]
        lines = [f"{'':34s}{'mean':>8s}{'sigma':>8s}{'min':>8s}{'max':>8s}"]
        for name, v in rows:
            if v.size == 0 or not np.isfinite(v).any():
                lines.append(f"{name:34s}{'-':>8s}{'-':>8s}{'-':>8s}{'-':>8s}")
                continue
            v = v[np.isfinite(v)]
            lines.append(f"{name:34s}{v.mean():8.2f}{v.std():8.2f}{v.min():8.2f}{v.max():8.2f}")
        return "\n".join(lines)


@dataclass(frozen=True)
class TrainedModel:
    image_sigma: np.ndarray
    """(12,) spread of the image descriptors over the training images (eq. 4.3)."""
    groups: list[ImageGroup]
    quality: Quality
    image_labels: np.ndarray
    """(n_images,) image group of every training image."""
    params: TrainingParams = field(default_factory=TrainingParams)


MIN_FEATURE_WEIGHT = 0.05


def feature_weights(free: np.ndarray, obstacle: np.ndarray) -> np.ndarray:
    """Fisher ratio of each feature between two classes' cells, scaled to mean 1 (ones if a class is missing)."""
    if free.shape[0] < 2 or obstacle.shape[0] < 2:
        return np.ones(N_CELL_FEATURES)
    ratio = np.abs(free.mean(axis=0) - obstacle.mean(axis=0)) / (free.std(axis=0) + obstacle.std(axis=0) + 1e-9)
    if not ratio.sum() > 0:
        return np.ones(N_CELL_FEATURES)
    w = np.maximum(ratio / ratio.mean(), MIN_FEATURE_WEIGHT)
    weights: np.ndarray = w / w.mean()
    return weights


def _class_groups(cells: np.ndarray, params: TrainingParams, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    if cells.shape[0] == 0:
        return np.zeros((0, N_CELL_FEATURES)), np.zeros(0, dtype=np.int64)
    if cells.shape[0] > params.max_cells:
        cells = cells[np.sort(rng.choice(cells.shape[0], params.max_cells, replace=False))]
    groups = agglomerate(cells, spread(cells), n_groups=min(params.n_cell_groups, cells.shape[0]),
                         k_error=params.k_error)
    keep = groups.counts >= min(params.min_cell_group, int(groups.counts.max()))
    return groups.means[keep], groups.counts[keep]


def train(images: Sequence[TrainingImage], params: TrainingParams | None = None) -> TrainedModel:
    """Group the images by lighting, then the cells of each class within each group."""
    params = params or TrainingParams()
    if len(images) < 2:
        raise ValueError(f"training needs at least 2 labelled images, got {len(images)}")
    descriptors = np.stack([im.descriptor for im in images])
    image_sigma = spread(descriptors)
    found = agglomerate(descriptors, image_sigma, n_groups=min(params.n_image_groups, len(images)),
                        k_error=params.k_error)
    rng = np.random.default_rng(params.seed)
    groups: list[ImageGroup] = []
    for g in range(found.means.shape[0]):
        member = np.flatnonzero(found.labels == g)
        in_group = [images[i] for i in member.tolist()]
        cells = np.concatenate([image.cells.reshape(-1, N_CELL_FEATURES) for image in in_group]).astype(np.float64)
        classes = np.concatenate([image.classes.reshape(-1) for image in in_group])
        labelled = (classes == FREE) | (classes == OBSTACLE)
        free, free_counts = _class_groups(cells[classes == FREE], params, rng)
        obstacle, obstacle_counts = _class_groups(cells[classes == OBSTACLE], params, rng)
        groups.append(ImageGroup(description=found.means[g], images=int(member.size), error=float(found.errors[g]),
                                 cell_sigma=spread(cells[labelled]) if labelled.any() else np.ones(N_CELL_FEATURES),
                                 cell_weight=feature_weights(cells[classes == FREE], cells[classes == OBSTACLE]),
                                 free=free, free_counts=free_counts, obstacle=obstacle,
                                 obstacle_counts=obstacle_counts))
    return TrainedModel(image_sigma=image_sigma, groups=groups,
                        quality=grouping_quality(descriptors, found, image_sigma),
                        image_labels=found.labels, params=params)


def grouping_quality(descriptors: np.ndarray, groups: Groups, sigma: np.ndarray) -> Quality:
    """Table 4.1 for a grouping of image descriptors."""
    d = distances(descriptors, groups.means, sigma)
    n = descriptors.shape[0]
    own = d[np.arange(n), groups.labels]
    if groups.means.shape[0] < 2:
        return Quality(own=own, other=np.full(n, np.inf))
    others = d.copy()
    others[np.arange(n), groups.labels] = np.inf
    return Quality(own=own, other=others.min(axis=1))

