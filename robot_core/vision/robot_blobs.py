"""Blobs of a robot's marker colours in an image (thesis 5.2.1, fig. 5.2: groupImageGridCells, fillColourBlobs).

"For each colour description, the similarity to each grid cell is calculated,
creating a grid of scores for each cell. From this, blobs are created by
joining adjacent cells of sufficient similarity ... Blobs are then filled
outwards to match the edge of each face visible on each robot as closely as
possible." Here: a 9 × 6 px cell belongs to a colour when that colour is its
nearest model (squared Mahalanobis distance) and the distance is under a χ²
bound; 4-connected cells form blobs; the largest blob of each colour is then
filled at pixel level inside the blob grown by one cell, with the pixel model,
cleaned by a morphological opening and closing, and filled to its convex hull
(a face, clipped by the image, is convex).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from agora.robot_core.vision.colour_model import (
    CELL_H_PX,
    CELL_W_PX,
    ColourModels,
    cell_means,
    pixel_features,
)

CELL_CHI2 = 16.27
"""χ² (3 degrees of freedom, 0.999) bound for a cell to match a colour."""
PIXEL_CHI2 = 16.27
"""The same bound for a pixel."""
MIN_BLOB_CELLS = 2
MIN_FACE_PX = 150


@dataclass(frozen=True)
class ColourBlob:
    """The filled pixels of one marker colour."""

    colour: int
    """Palette index."""
    cells: int
    """Cells in the seeding blob."""
    mask: np.ndarray
    """(H, W) bool pixels of the face."""

    @property
    def pixels(self) -> int:
        """Size of the filled blob [px]."""
        return int(self.mask.sum())


@dataclass(frozen=True)
class CellScores:
    """Every cell's nearest colour and distance, computed once per image."""

    features: np.ndarray
    """(H, W, 3) pixel features."""
    nearest: np.ndarray
    """(rows, cols) palette index of the nearest colour model."""
    distance2: np.ndarray
    """(rows, cols) squared Mahalanobis distance to it."""


def score_cells(rgb: np.ndarray, models: ColourModels) -> CellScores:
    """Features of every pixel and the nearest colour of every cell (calcAppearanceScores)."""
    features = pixel_features(rgb)
    distances = models.cell_distances(cell_means(features))
    best = distances.argmin(axis=0)
    colours = np.array(models.colours)
    return CellScores(features=features, nearest=colours[best],
                      distance2=np.take_along_axis(distances, best[None], axis=0)[0])


def colour_blob(scores: CellScores, models: ColourModels, colour: int) -> ColourBlob | None:
    """The largest blob of one colour, filled to the face edges; None if there is none."""
    if colour not in models.cells:
        return None
    cells = ((scores.nearest == colour) & (scores.distance2 < CELL_CHI2)).astype(np.uint8)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(cells, connectivity=4)
    if n <= 1:
        return None
    biggest = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    n_cells = int(stats[biggest, cv2.CC_STAT_AREA])
    if n_cells < MIN_BLOB_CELLS:
        return None
    seed = labels == biggest
    # Grow the blob by one cell and look at single pixels there.
    grown = cv2.dilate(seed.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    h, w = scores.features.shape[:2]
    region = np.zeros((h, w), bool)
    region[: grown.shape[0] * CELL_H_PX, : grown.shape[1] * CELL_W_PX] = np.repeat(
        np.repeat(grown, CELL_H_PX, axis=0), CELL_W_PX, axis=1)
    # The image remainder beyond the last whole cells belongs to the blob's edge cells.
    region[grown.shape[0] * CELL_H_PX :, :] |= region[grown.shape[0] * CELL_H_PX - 1, :][None, :]
    region[:, grown.shape[1] * CELL_W_PX :] |= region[:, grown.shape[1] * CELL_W_PX - 1][:, None]
    rows, cols = np.nonzero(region)
    y0, y1, x0, x1 = rows.min(), rows.max() + 1, cols.min(), cols.max() + 1
    window = scores.features[y0:y1, x0:x1]
    mine = models.pixels[colour].distance2(window)
    # Competing colours: those nearest to some cell of the grown blob (the others are far anyway).
    rivals = sorted(set(scores.nearest[grown].tolist()) - {colour})
    candidate = (mine < PIXEL_CHI2) & region[y0:y1, x0:x1]
    # Only the candidates need comparing with the rivals.
    features = window[candidate]
    nearest = np.ones(features.shape[0], bool)
    for rival in rivals:
        nearest &= mine[candidate] < models.pixels[rival].distance2(features)
    candidate[candidate] = nearest
    seeded = candidate.astype(np.uint8)
    kernel = np.ones((3, 3), np.uint8)
    keep = cv2.morphologyEx(cv2.morphologyEx(seeded, cv2.MORPH_OPEN, kernel), cv2.MORPH_CLOSE, kernel)
    # The connected piece that overlaps the seeding cells most.
    n, labels = cv2.connectedComponents(keep, connectivity=8)
    if n <= 1:
        return None
    seed_px = np.zeros((h, w), bool)
    seed_px[: seed.shape[0] * CELL_H_PX, : seed.shape[1] * CELL_W_PX] = np.repeat(
        np.repeat(seed, CELL_H_PX, axis=0), CELL_W_PX, axis=1)
    overlap = np.bincount(labels[seed_px[y0:y1, x0:x1]], minlength=n)
    overlap[0] = 0
    piece = labels == int(np.argmax(overlap))
    if overlap.max() == 0 or piece.sum() < MIN_FACE_PX:
        return None
    # A face seen by a pinhole camera, clipped by the image, is convex: fill the piece's hull,
    # which closes the gaps noise bites into dark faces (a gap would look like an edge).
    rows = np.nonzero(piece.any(axis=1))[0]
    first = np.argmax(piece[rows], axis=1)
    last = piece.shape[1] - 1 - np.argmax(piece[rows, ::-1], axis=1)
    ends = np.concatenate([np.column_stack([first, rows]), np.column_stack([last, rows])]).astype(np.int32)
    hull = cv2.convexHull(ends)
    filled = np.zeros(piece.shape, np.uint8)
    cv2.fillConvexPoly(filled, hull, 1)
    mask = np.zeros((h, w), bool)
    mask[y0:y1, x0:x1] = filled > 0
    return ColourBlob(colour=colour, cells=n_cells, mask=mask)
