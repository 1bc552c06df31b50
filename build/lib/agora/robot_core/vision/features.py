"""Appearance features of image cells and whole images (thesis 4.2.3, eqs. 4.1 and 4.2).

An image is divided into a grid of cells 9 pixels wide and 6 pixels high,
which the thesis chose because they map to roughly square patches of floor.
Each cell is described by 6 values in Hue-Saturation-Intensity space (eq. 4.1):

    c = [H, S, I, var H, var S, var I]

means and variances of the cell's pixels, the variances standing for texture.
Each image is described by 12 values (eq. 4.2): the mean of each of the six
cell features over the cells, then the variance over the cells of H, S and I,
then the variance over the cells of var H, var S and var I.

Choices where the thesis is vague, stated here:

- HSI is the textbook cylindrical conversion: I = (R + G + B) / 3,
  S = 1 - min(R, G, B) / I, H the angle of the chromatic vector; all three are
  scaled to 0..255, as the numbers of the thesis's model files suggest (fig. 4.5).
- Hue is averaged as a plain number, as the equations are written (no circular
  mean); the training normalises every feature by its spread anyway.
- A 176 x 143 frame holds 19 x 23 whole cells; of the 5 pixels left over on
  each axis, the columns are dropped 2 left / 3 right and the rows at the TOP
  of the image, so the bottom rows (the nearest floor) are always in the grid.

Pure numpy; one frame's features take well under a millisecond (see
``bench/vision_classify.py``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

CELL_W_PX = 9
"""Width of an image cell [px] (4.2.3)."""
CELL_H_PX = 6
"""Height of an image cell [px] (4.2.3)."""
N_CELL_FEATURES = 6
N_IMAGE_FEATURES = 12

FREE = 0
"""Cell class: free floor."""
OBSTACLE = 1
"""Cell class: an obstacle."""
UNCLASSIFIED = 2
"""Cell class: the classifier is not confident / the truth is unknown (robots, nothing seen)."""

_HUE_SCALE = 255.0 / (2.0 * np.pi)
_SQRT3 = float(np.sqrt(3.0))


@dataclass(frozen=True)
class CellGrid:
    """Where the 9 x 6-pixel cells lie in an image of ``width_px`` x ``height_px``."""

    width_px: int = 176
    height_px: int = 143
    cell_w_px: int = CELL_W_PX
    cell_h_px: int = CELL_H_PX

    def __post_init__(self) -> None:
        if self.cell_w_px <= 0 or self.cell_h_px <= 0:
            raise ValueError(f"cell size must be positive, got {self.cell_w_px} x {self.cell_h_px} px")
        if self.width_px < self.cell_w_px or self.height_px < self.cell_h_px:
            raise ValueError(f"an image of {self.width_px} x {self.height_px} px holds no "
                             f"{self.cell_w_px} x {self.cell_h_px} px cell")

    @property
    def cols(self) -> int:
        return self.width_px // self.cell_w_px

    @property
    def rows(self) -> int:
        return self.height_px // self.cell_h_px

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, cols) of cells."""
        return (self.rows, self.cols)

    @property
    def u0_px(self) -> int:
        """First pixel column of the grid."""
        return (self.width_px - self.cols * self.cell_w_px) // 2

    @property
    def v0_px(self) -> int:
        """First pixel row of the grid (the leftover rows are dropped at the top)."""
        return self.height_px - self.rows * self.cell_h_px

    def crop(self, image: np.ndarray) -> np.ndarray:
        """The part of an (H, W, ...) image covered by the grid."""
        if image.shape[0] != self.height_px or image.shape[1] != self.width_px:
            raise ValueError(f"image is {image.shape[1]} x {image.shape[0]} px, the grid expects "
                             f"{self.width_px} x {self.height_px}")
        return image[self.v0_px:, self.u0_px:self.u0_px + self.cols * self.cell_w_px]

    def blocks(self, image: np.ndarray) -> np.ndarray:
        """(rows, cols, cell_h*cell_w, ...) pixels of every cell."""
        cropped = self.crop(image)
        rest = cropped.shape[2:]
        b = cropped.reshape(self.rows, self.cell_h_px, self.cols, self.cell_w_px, *rest)
        b = np.moveaxis(b, 2, 1)
        return b.reshape(self.rows, self.cols, self.cell_h_px * self.cell_w_px, *rest)

    def cell_centres_px(self) -> tuple[np.ndarray, np.ndarray]:
        """(rows, cols) pixel coordinates u (right), v (down) of each cell's centre [px]."""
        u = self.u0_px + (np.arange(self.cols) + 0.5) * self.cell_w_px - 0.5
        v = self.v0_px + (np.arange(self.rows) + 0.5) * self.cell_h_px - 0.5
        return np.broadcast_to(u[None, :], self.shape), np.broadcast_to(v[:, None], self.shape)

    def cell_bottoms_px(self) -> tuple[np.ndarray, np.ndarray]:
        """(rows, cols) pixel coordinates of the middle of each cell's bottom edge [px]."""
        u, _ = self.cell_centres_px()
        v = self.v0_px + (np.arange(self.rows) + 1.0) * self.cell_h_px - 0.5
        return u, np.broadcast_to(v[:, None], self.shape)


def rgb_to_hsi(rgb: np.ndarray) -> np.ndarray:
    """(..., 3) uint8 RGB -> (..., 3) float32 H, S, I, each scaled to 0..255."""
    if rgb.ndim < 1 or rgb.shape[-1] != 3:
        raise ValueError(f"expected (..., 3) RGB, got shape {rgb.shape}")
    x = rgb.astype(np.float32)
    r, g, b = x[..., 0], x[..., 1], x[..., 2]
    total = r + g + b
    intensity = total * np.float32(1.0 / 3.0)
    low = np.minimum(np.minimum(r, g), b)
    with np.errstate(divide="ignore", invalid="ignore"):
        saturation = np.where(total > 0, 1.0 - 3.0 * low / total, 0.0).astype(np.float32) * np.float32(255.0)
    hue = np.arctan2(np.float32(_SQRT3) * (g - b), 2.0 * r - g - b)
    hue = np.where(hue < 0, hue + np.float32(2.0 * np.pi), hue) * np.float32(_HUE_SCALE)
    return np.stack([hue, saturation, intensity], axis=-1)


def cell_features(rgb: np.ndarray, grid: CellGrid | None = None) -> np.ndarray:
    """Eq. 4.1 for every cell: (rows, cols, 6) float32 [H, S, I, var H, var S, var I]."""
    rgb = np.asarray(rgb)
    if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"expected an (H, W, 3) uint8 image, got {rgb.dtype} {rgb.shape}")
    grid = grid or CellGrid(width_px=rgb.shape[1], height_px=rgb.shape[0])
    hsi = rgb_to_hsi(grid.crop(rgb))
    # Sums over the 6 rows of each cell, then over its 9 columns: two cheap reductions
    # on contiguous memory instead of one over a strided (rows, cols, 54, 3) view.
    rows, cols, w = grid.rows, grid.cols, grid.cell_w_px
    stacked = hsi.reshape(rows, grid.cell_h_px, cols * w * 3)
    s1 = stacked.sum(axis=1).reshape(rows, cols, w, 3).sum(axis=2)
    s2 = (stacked * stacked).sum(axis=1).reshape(rows, cols, w, 3).sum(axis=2)
    n = np.float32(grid.cell_w_px * grid.cell_h_px)
    mean = s1 / n
    var = s2 / n - mean * mean
    np.maximum(var, 0.0, out=var)  # rounding can make a flat cell's variance a hair negative
    return np.concatenate([mean, var], axis=-1).astype(np.float32)


def image_features(cells: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """Eq. 4.2 from the cells of one image: (12,) float64.

    mask: optional (rows, cols) bool, the cells to describe the image by
    (default all); at least one must be set.
    """
    flat = np.asarray(cells, dtype=np.float64).reshape(-1, N_CELL_FEATURES)
    if mask is not None:
        flat = flat[np.asarray(mask, dtype=bool).reshape(-1)]
    if flat.shape[0] == 0:
        raise ValueError("an image needs at least one cell to be described")
    mean = flat.mean(axis=0)
    var = flat.var(axis=0)
    return np.concatenate([mean, var[:3], var[3:]])


def cell_labels(pixel_labels: np.ndarray, grid: CellGrid, *, free_label: int, obstacle_label: int,
                confident_fraction: float = 0.8) -> tuple[np.ndarray, np.ndarray]:
    """Per-cell truth from per-pixel labels: the majority label of the cell's pixels.

    Returns ``(classes, confident)``, both (rows, cols): classes is FREE or
    OBSTACLE where the majority of the pixels is ``free_label`` or
    ``obstacle_label``, UNCLASSIFIED where the majority is any other label
    (another robot, nothing seen); confident is True where at least
    ``confident_fraction`` of the pixels carry the majority label (the
    "confident" truth of fig. 4.7; mixed cells on an edge are not).
    """
    blocks = grid.blocks(np.asarray(pixel_labels))
    n = blocks.shape[2]
    labels = np.unique(blocks)
    counts = np.stack([(blocks == lab).sum(axis=2) for lab in labels], axis=-1)
    best = counts.argmax(axis=-1)
    majority = labels[best]
    share = counts.max(axis=-1) / n
    classes = np.full(grid.shape, UNCLASSIFIED, dtype=np.uint8)
    classes[majority == free_label] = FREE
    classes[majority == obstacle_label] = OBSTACLE
    return classes, share >= confident_fraction
