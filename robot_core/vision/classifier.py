"""The appearance-based obstacle classifier a robot runs on every frame (thesis 4.2.3, eq. 4.5, fig. 4.7).

Every cell ct of a test image it is compared with the appearances o of free
floor and of obstacles of the k lighting groups g most similar to the image:

    sim(ct, it) = wc sim(ct, o) + wi sim(it, g)            (eq. 4.5)

with wc = 1 and wi = 0.5 as in the thesis. The best (smallest) score for an
obstacle is compared with the best score for free floor; when they differ by
more than the confidence margin the cell takes the better class, otherwise it
is left unclassified and does not reach the map.

Choices where the thesis is vague, stated here:

- sim(ct, o) is the L1 distance normalised per feature (as eq. 4.3) by the
  spread of cell features over ALL the labelled cells of o's image group, so
  that free and obstacle scores of a group are measured on one scale, and
  weighted per feature by how well the feature separated the classes in that
  group during training (``training.feature_weights``).
- sim(it, g) is eq. 4.3 with the image spread of the training set.
- k defaults to 2 nearest lighting groups, chosen per class among the groups
  that hold appearances of that class (a lighting group whose images showed
  no obstacle has no obstacle appearances to compare with).

:class:`ObstacleModel` is the model as flat arrays; ``model_file`` reads and
writes it, ``from_trained`` builds it from the training's output.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from agora.robot_core.vision.features import (
    FREE,
    N_CELL_FEATURES,
    N_IMAGE_FEATURES,
    OBSTACLE,
    UNCLASSIFIED,
    CellGrid,
    cell_features,
    image_features,
)
from agora.robot_core.vision.training import TrainedModel


@dataclass(frozen=True)
class ClassifierParams:
    wc: float = 1.0
    """Weight of the cell's similarity to an appearance (eq. 4.5)."""
    wi: float = 0.5
    """Weight of the image's similarity to the appearance's lighting group (eq. 4.5)."""
    k_nearest: int = 2
    """Lighting groups whose appearances are compared."""
    confidence: float = 1.0
    """Margin between the best obstacle and best free score below which a cell is unclassified."""

    def __post_init__(self) -> None:
        if self.wc <= 0 or self.wi < 0:
            raise ValueError(f"need wc > 0 and wi >= 0, got wc={self.wc}, wi={self.wi}")
        if self.k_nearest < 1:
            raise ValueError(f"k_nearest must be at least 1, got {self.k_nearest}")
        if self.confidence < 0:
            raise ValueError(f"confidence must be >= 0, got {self.confidence}")


@dataclass(frozen=True)
class ObstacleModel:
    """A trained appearance model (what the thesis compiled into the robots' code, fig. 4.5 / 4.6)."""

    grid: CellGrid
    image_sigma: np.ndarray
    """(12,) image feature spread."""
    group_descriptions: np.ndarray
    """(G, 12) lighting-group descriptions."""
    group_images: np.ndarray
    """(G,) training images per group."""
    cell_sigma: np.ndarray
    """(G, 6) cell feature spread per group."""
    cell_weight: np.ndarray
    """(G, 6) discriminative weight of each cell feature per group (mean 1)."""
    prototypes: np.ndarray
    """(P, 6) appearances."""
    prototype_group: np.ndarray
    """(P,) lighting group of each appearance."""
    prototype_class: np.ndarray
    """(P,) FREE or OBSTACLE."""
    prototype_counts: np.ndarray
    """(P,) training cells behind each appearance."""
    params: ClassifierParams = field(default_factory=ClassifierParams)
    info: dict[str, Any] = field(default_factory=dict)
    """Free-form training record (image count, grouping quality, source)."""

    def __post_init__(self) -> None:
        g = self.group_descriptions.shape[0]
        p = self.prototypes.shape[0]
        checks = [
            (self.image_sigma.shape == (N_IMAGE_FEATURES,), f"image_sigma shape {self.image_sigma.shape}"),
            (self.group_descriptions.shape == (g, N_IMAGE_FEATURES),
             f"group_descriptions shape {self.group_descriptions.shape}"),
            (self.group_images.shape == (g,), f"group_images shape {self.group_images.shape}"),
            (self.cell_sigma.shape == (g, N_CELL_FEATURES), f"cell_sigma shape {self.cell_sigma.shape}"),
            (self.cell_weight.shape == (g, N_CELL_FEATURES), f"cell_weight shape {self.cell_weight.shape}"),
            (self.prototypes.shape == (p, N_CELL_FEATURES), f"prototypes shape {self.prototypes.shape}"),
            (self.prototype_group.shape == (p,) and self.prototype_class.shape == (p,)
             and self.prototype_counts.shape == (p,), "prototype_group/class/counts must have one entry per prototype"),
            (g >= 1, "the model has no lighting group"),
            (bool(np.all((self.prototype_group >= 0) & (self.prototype_group < g))), "prototype_group out of range"),
            (bool(np.all(np.isin(self.prototype_class, (FREE, OBSTACLE)))), "prototype_class must be FREE or OBSTACLE"),
            (bool(np.all(self.image_sigma > 0) and np.all(self.cell_sigma > 0)), "spreads must be positive"),
            (bool(np.all(self.cell_weight > 0)), "feature weights must be positive"),
        ]
        for ok, what in checks:
            if not ok:
                raise ValueError(f"inconsistent obstacle model: {what}")
        if not (np.any(self.prototype_class == FREE) and np.any(self.prototype_class == OBSTACLE)):
            raise ValueError("inconsistent obstacle model: it needs appearances of both free floor and obstacles")

    @property
    def n_groups(self) -> int:
        return int(self.group_descriptions.shape[0])

    @property
    def group_has(self) -> dict[int, np.ndarray]:
        """Per class, (G,) True for the lighting groups that hold appearances of it."""
        cached = self.__dict__.get("_group_has")
        if cached is None:
            cached = {cls: np.isin(np.arange(self.n_groups), self.prototype_group[self.prototype_class == cls])
                      for cls in (FREE, OBSTACLE)}
            object.__setattr__(self, "_group_has", cached)
        return cached


def from_trained(trained: TrainedModel, *, grid: CellGrid, params: ClassifierParams | None = None,
                 info: dict[str, Any] | None = None) -> ObstacleModel:
    """Flatten the training's output into the model a robot runs."""
    protos, group, cls, counts = [], [], [], []
    for g, ig in enumerate(trained.groups):
        for label, arr, n in ((FREE, ig.free, ig.free_counts), (OBSTACLE, ig.obstacle, ig.obstacle_counts)):
            protos.append(np.asarray(arr, dtype=np.float64).reshape(-1, N_CELL_FEATURES))
            group.append(np.full(len(arr), g))
            cls.append(np.full(len(arr), label))
            counts.append(np.asarray(n))
    q = trained.quality
    record = {"images": int(trained.image_labels.size),
              "quality_own_mean": float(q.own.mean()),
              "quality_ratio_mean": float(np.nanmean(np.where(np.isfinite(q.ratio), q.ratio, np.nan)))
              if np.isfinite(q.ratio).any() else None}
    record.update(info or {})
    return ObstacleModel(
        grid=grid,
        image_sigma=np.asarray(trained.image_sigma, dtype=np.float64),
        group_descriptions=np.stack([ig.description for ig in trained.groups]).astype(np.float64),
        group_images=np.array([ig.images for ig in trained.groups], dtype=np.int64),
        cell_sigma=np.stack([ig.cell_sigma for ig in trained.groups]).astype(np.float64),
        cell_weight=np.stack([ig.cell_weight for ig in trained.groups]).astype(np.float64),
        prototypes=np.concatenate(protos).astype(np.float32),
        prototype_group=np.concatenate(group).astype(np.int64),
        prototype_class=np.concatenate(cls).astype(np.uint8),
        prototype_counts=np.concatenate(counts).astype(np.int64),
        params=params or ClassifierParams(),
        info=record,
    )


@dataclass(frozen=True)
class Classification:
    """What the classifier made of one frame."""

    classes: np.ndarray
    """(rows, cols) uint8 FREE, OBSTACLE or UNCLASSIFIED."""
    margin: np.ndarray
    """(rows, cols) float32 best free score minus best obstacle score (> 0: looks like an obstacle)."""
    groups: np.ndarray
    """The lighting groups compared (for free floor, then obstacles), nearest first."""


def classify_cells(model: ObstacleModel, cells: np.ndarray, *,
                   params: ClassifierParams | None = None) -> Classification:
    """Eq. 4.5 for cell features (rows, cols, 6) of one image."""
    p = params or model.params
    shape = cells.shape[:2]
    flat = np.asarray(cells, dtype=np.float32).reshape(-1, N_CELL_FEATURES)
    image = image_features(cells)
    d_image = (np.abs(image - model.group_descriptions) / model.image_sigma).sum(axis=1)
    order = np.argsort(d_image, kind="stable")
    # Per class, the k most similar lighting groups that hold appearances of that class.
    chosen = np.zeros(model.prototypes.shape[0], dtype=bool)
    nearest: list[int] = []
    for cls in (FREE, OBSTACLE):
        has = model.group_has[cls][order]
        picked = order[has][:p.k_nearest]
        chosen |= np.isin(model.prototype_group, picked) & (model.prototype_class == cls)
        nearest += [int(g) for g in picked if g not in nearest]
    protos = model.prototypes[chosen].astype(np.float32)
    groups = model.prototype_group[chosen]
    inv_sigma = (model.cell_weight[groups] / model.cell_sigma[groups]).astype(np.float32)
    # wc * sum_f |c_f - o_f| / sigma_f, accumulated one feature at a time in place
    # (no (N, P, 6) temporary): the cost of a frame is a few (N, P) passes.
    by_feature = np.ascontiguousarray(flat.T)
    score = np.zeros((flat.shape[0], protos.shape[0]), dtype=np.float32)
    term = np.empty_like(score)
    for f in range(N_CELL_FEATURES):
        np.subtract(by_feature[f][:, None], protos[None, :, f], out=term)
        np.abs(term, out=term)
        term *= inv_sigma[None, :, f]
        score += term
    score *= np.float32(p.wc)
    score += (p.wi * d_image[groups]).astype(np.float32)[None, :]
    is_obstacle = model.prototype_class[chosen] == OBSTACLE
    big = np.float32(np.inf)
    best_obstacle = np.where(is_obstacle[None, :], score, big).min(axis=1) if is_obstacle.any() \
        else np.full(flat.shape[0], big)
    best_free = np.where(~is_obstacle[None, :], score, big).min(axis=1) if (~is_obstacle).any() \
        else np.full(flat.shape[0], big)
    with np.errstate(invalid="ignore"):
        margin = best_free - best_obstacle  # both classes always have k groups (the model holds both)
    classes = np.full(flat.shape[0], UNCLASSIFIED, dtype=np.uint8)
    classes[margin > p.confidence] = OBSTACLE
    classes[margin < -p.confidence] = FREE
    return Classification(classes=classes.reshape(shape),
                          margin=np.nan_to_num(margin).reshape(shape).astype(np.float32),
                          groups=np.array(nearest))


def classify(model: ObstacleModel, rgb: np.ndarray, *, params: ClassifierParams | None = None) -> Classification:
    """Classify every cell of an (H, W, 3) uint8 frame."""
    return classify_cells(model, cell_features(rgb, model.grid), params=params)
