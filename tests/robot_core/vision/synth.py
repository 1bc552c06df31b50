"""Small synthetic camera images for the classifier's unit tests.

Two textures (a smooth beige floor; a striped, bluish obstacle) under two
lighting conditions (bright and white; dim and warm). An image shows floor
below a horizon row and the obstacle above it, or the obstacle in a block of
columns, with Gaussian noise; labels are per pixel (0 free, 1 obstacle).
"""

from __future__ import annotations

import numpy as np

W, H = 176, 143
LIGHTS = {"bright": (1.0, np.array([1.0, 1.0, 1.0])), "dim": (0.45, np.array([1.15, 0.95, 0.7]))}


def floor_rgb(rng: np.random.Generator, shape: tuple[int, int]) -> np.ndarray:
    base = np.array([200.0, 170.0, 120.0])
    return base + rng.normal(0.0, 6.0, (*shape, 3))


def obstacle_rgb(rng: np.random.Generator, shape: tuple[int, int]) -> np.ndarray:
    stripes = ((np.arange(shape[1]) // 3) % 2).astype(float)[None, :, None]
    base = np.array([60.0, 90.0, 160.0]) + 50.0 * stripes
    return np.broadcast_to(base, (*shape, 3)) + rng.normal(0.0, 6.0, (*shape, 3))


def image(rng: np.random.Generator, light: str, *, horizon_px: int, block: tuple[int, int] | None = None
          ) -> tuple[np.ndarray, np.ndarray]:
    """(rgb uint8, labels uint8): obstacle above ``horizon_px`` and in the columns of ``block``."""
    labels = np.zeros((H, W), dtype=np.uint8)
    labels[:horizon_px] = 1
    if block is not None:
        labels[:, block[0]:block[1]] = 1
    rgb = np.where(labels[..., None] == 1, obstacle_rgb(rng, (H, W)), floor_rgb(rng, (H, W)))
    gain, tint = LIGHTS[light]
    rgb = rgb * gain * tint + rng.normal(0.0, 3.0, rgb.shape)
    return np.clip(rgb, 0, 255).astype(np.uint8), labels


def dataset(seed: int, n_per_light: int, *, horizons_px: tuple[int, int] = (10, 100)
            ) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """(light, rgb, labels) for n images per lighting condition, horizons and blocks varied."""
    rng = np.random.default_rng(seed)
    out = []
    for light in LIGHTS:
        for _ in range(n_per_light):
            horizon = int(rng.integers(*horizons_px))
            block = None
            if rng.random() < 0.5:
                u = int(rng.integers(0, 140))
                block = (u, u + int(rng.integers(18, 36)))
            rgb, labels = image(rng, light, horizon_px=horizon, block=block)
            out.append((light, rgb, labels))
    return out
