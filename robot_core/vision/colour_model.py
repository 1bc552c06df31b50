"""Colour models of the robots' marker colours (thesis 5.2.1, table 5.1).

The thesis's training application describes "the colours attached to each
robot" from labelled training images, and the robot scores every image cell
against each colour description. Here a colour is a Gaussian in a lighting-
tolerant colour space: normalised chromaticity ``r = R/(R+G+B)``,
``g = G/(R+G+B)`` (a room's brighter or dimmer light scales R, G and B alike and
leaves them unchanged) and ``log`` intensity (which the light does change, so
its learned variance is widened by LIGHTING_LOG_SIGMA). Each palette colour gets a mean and covariance
twice: over image cells of 9 × 6 px (eq. 4.1's cells, for seeding blobs) and
over single pixels (for filling blobs out to the face edges, where pixel noise
is larger).

Pure: arrays in, arrays out; training takes any iterable of labelled frames.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

CELL_W_PX, CELL_H_PX = 9, 6
"""Image cell size (4.2.3): 9 × 6 px roughly square on the ground."""
CELL_MIN_FILL = 0.8
"""A training cell counts for a colour when this share of its pixels shows it."""
_REGULARISE = 1e-5
LIGHTING_LOG_SIGMA = 0.35
"""Added to the learned spread of log intensity: rooms are lit ×0.5–×1.5 (4.2.3, fig. 4.4), and a
training set seldom sees every colour under every light, so the models must not insist on the
brightness they happened to see."""


def pixel_features(rgb: np.ndarray) -> np.ndarray:
    """(H, W, 3) float32 features (r, g, log intensity) of an (H, W, 3) uint8 image."""
    pixels = np.asarray(rgb, dtype=np.float32)
    total = pixels.sum(axis=-1) + 3.0  # +1 per channel keeps black defined
    features = np.empty(pixels.shape, np.float32)
    np.divide(pixels[..., 0] + 1.0, total, out=features[..., 0])
    np.divide(pixels[..., 1] + 1.0, total, out=features[..., 1])
    np.log(total * (1.0 / 3.0), out=features[..., 2])
    return features


def cell_grid(height_px: int, width_px: int) -> tuple[int, int]:
    """(rows, columns) of whole cells in an image."""
    return height_px // CELL_H_PX, width_px // CELL_W_PX


def cell_means(values: np.ndarray) -> np.ndarray:
    """(rows, cols, ...) means of a per-pixel array over whole 9 × 6 cells (the remainder is dropped)."""
    rows, cols = cell_grid(values.shape[0], values.shape[1])
    cropped = values[: rows * CELL_H_PX, : cols * CELL_W_PX]
    shaped = cropped.reshape((rows, CELL_H_PX, cols, CELL_W_PX) + values.shape[2:])
    means: np.ndarray = shaped.mean(axis=(1, 3))
    return means


@dataclass(frozen=True)
class Gaussian:
    """Mean and covariance of one colour's features."""

    mean: np.ndarray
    """(3,) mean feature."""
    cov: np.ndarray
    """(3, 3) covariance."""
    count: int
    """Training samples it was estimated from."""
    whiten: np.ndarray = field(init=False, repr=False, compare=False)
    """W with W Wᵀ = cov⁻¹, so that |(x − mean) W|² is the squared Mahalanobis distance."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "whiten", np.linalg.cholesky(np.linalg.inv(self.cov)).astype(np.float32))

    @classmethod
    def fit(cls, samples: np.ndarray) -> Gaussian:
        """Fit to (N, 3) samples, N ≥ 4."""
        if samples.shape[0] < 4:
            raise ValueError(f"need at least 4 samples to fit a colour, got {samples.shape[0]}")
        cov = np.cov(samples.astype(np.float64), rowvar=False) + _REGULARISE * np.eye(3)
        cov[2, 2] += LIGHTING_LOG_SIGMA**2
        return cls(mean=samples.mean(axis=0, dtype=np.float64), cov=cov, count=int(samples.shape[0]))

    def distance2(self, features: np.ndarray) -> np.ndarray:
        """Squared Mahalanobis distance of (..., 3) features."""
        y = (features - self.mean.astype(np.float32)) @ self.whiten
        squared: np.ndarray = np.einsum("...i,...i->...", y, y)
        return squared


@dataclass(frozen=True)
class ColourModels:
    """Cell and pixel Gaussians for every palette colour that appeared in training."""

    cells: dict[int, Gaussian]
    """Palette index → model over 9 × 6 cell means."""
    pixels: dict[int, Gaussian]
    """Palette index → model over single pixels."""

    @property
    def colours(self) -> list[int]:
        """Palette indices with a model, sorted."""
        return sorted(self.cells)

    def cell_distances(self, cell_features: np.ndarray) -> np.ndarray:
        """(C, rows, cols) squared Mahalanobis distance of every cell to every colour (order: ``colours``)."""
        return np.stack([self.cells[c].distance2(cell_features) for c in self.colours])


def train_colour_models(frames: Iterable[tuple[np.ndarray, np.ndarray]]) -> ColourModels:
    """Learn the models from labelled frames: (rgb (H, W, 3) uint8, colour index (H, W), −1 = none).

    Pixels train the pixel models; cells at least CELL_MIN_FILL one colour
    train that colour's cell model. Raises ValueError if a colour has too
    few samples for a covariance.
    """
    pixel_samples: dict[int, list[np.ndarray]] = {}
    cell_samples: dict[int, list[np.ndarray]] = {}
    for rgb, colour_index in frames:
        features = pixel_features(rgb)
        index = np.asarray(colour_index)
        for colour in np.unique(index[index >= 0]):
            mine = index == colour
            pixel_samples.setdefault(int(colour), []).append(features[mine])
            share = cell_means(mine.astype(np.float64))
            feature_means = cell_means(features)
            cell_samples.setdefault(int(colour), []).append(feature_means[share >= CELL_MIN_FILL])
    pixels = {c: Gaussian.fit(np.concatenate(v)) for c, v in pixel_samples.items()}
    cells: dict[int, Gaussian] = {}
    for c, v in cell_samples.items():
        stacked = np.concatenate(v)
        cells[c] = Gaussian.fit(stacked) if stacked.shape[0] >= 4 else pixels[c]
    if not pixels:
        raise ValueError("no marker colours in the training frames")
    return ColourModels(cells=cells, pixels=pixels)
