"""A floor dressed for the synthetic camera (thesis 4.2.3, figs. 4.2 and 4.4).

The thesis's robots told free floor from obstacles by appearance alone (hue,
intensity, texture), and found that appearance "would vary greatly based on the
lighting conditions" between places and over the day (fig. 4.4). A
:class:`Scene` gives a :class:`~sim.floors.Floor` what the renderer needs for
that: rooms (regions) with their own floor texture and wall paint, obstacles
with a height (walls taller than the view, furniture lower than the camera, so
its top shows), furniture colours, and lighting that differs between rooms and
drifts slowly with the tick.

Colours come from three disjoint families (:data:`FLOOR_COLOURS`,
:data:`WALL_COLOURS`, :data:`FURNITURE_COLOURS`): floors warm and clearly
tinted, walls near-white or grey paints, furniture cool and darker. Each room,
wall and piece of furniture draws its own colour, pattern and light, so scenes
differ from seed to seed, but what is floor in one scene never has the hue and
saturation of a wall or a cupboard in another. That is what the thesis's
classifier assumes of real buildings: it is trained once for a robot platform
on appearance alone (4.2.3), and free floor must look like free floor
wherever the robot is; the light (brightness) is what varies most.

Regions are the rooms of the floor plan: free space eroded until doorways
(≤ 0.84 m) close, its connected pieces, and every cell given the nearest piece.
Walls are the occupied cells connected to the border; every other occupied
blob is furniture. Everything is drawn from ``seed``, so a seed gives one scene.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from agora.robot_core.vision.robot_faces import RobotBox
from agora.sim.floors import Floor

WALL_HEIGHT_M = 2.0
"""Walls: taller than anything the camera can see over."""
FURNITURE_HEIGHT_M = (0.03, 0.09)
"""Furniture heights are drawn in this range [m]: lower than the camera, so tops show."""
DOORWAY_CLOSE_M = 0.42
"""Erosion radius that closes doorways when finding rooms [m]."""
NOISE_TILE_PX = 64
NOISE_CELL_M = 0.01
"""One texel of the shared value-noise texture covers this much floor [m]."""
TILES, PLANKS, CARPET = 0, 1, 2
"""Floor pattern kinds."""


@dataclass(frozen=True)
class ColourFamily:
    """A range of HSV colours (hue [deg], wrapping through 360 when hi < lo; saturation and value in 0..1)."""

    hue_deg: tuple[float, float]
    saturation: tuple[float, float]
    value: tuple[float, float]


FLOOR_COLOURS = ColourFamily(hue_deg=(20.0, 55.0), saturation=(0.25, 0.55), value=(0.35, 0.75))
"""Floors: wood, cork, terracotta, beige carpet and tiles: warm and clearly tinted."""
WALL_COLOURS = ColourFamily(hue_deg=(80.0, 340.0), saturation=(0.0, 0.1), value=(0.55, 0.9))
"""Walls: white, grey and pale cool paints, nearly untinted and never in the floors' hues."""
FURNITURE_COLOURS = ColourFamily(hue_deg=(170.0, 270.0), saturation=(0.12, 0.35), value=(0.2, 0.6))
"""Furniture: slate, blue-grey, teal: cool and darker."""


@dataclass(frozen=True, eq=False)
class Scene:
    """Appearance of one floor: per-cell region, height and obstacle colour; per-region texture and light."""

    floor: Floor
    seed: int
    region: np.ndarray
    """int32 [iy, ix] room of each cell."""
    height_m: np.ndarray
    """float32 [iy, ix] obstacle height; 0 on free cells [m]."""
    obstacle_rgb: np.ndarray
    """float32 [iy, ix, 3] base colour of each occupied cell (walls: the room's paint)."""
    floor_rgb: np.ndarray
    """float32 (R, 3) base floor colour per region."""
    floor_kind: np.ndarray
    """int32 (R,) TILES, PLANKS or CARPET."""
    floor_tile_m: np.ndarray
    """float32 (R,) tile or plank size [m]."""
    floor_contrast: np.ndarray
    """float32 (R,) strength of the floor pattern."""
    light_gain: np.ndarray
    """float32 (R,) mean brightness of each room's light."""
    light_swing: np.ndarray
    """float32 (R,) relative amplitude of the slow drift of the light."""
    light_period_ticks: np.ndarray
    """float32 (R,) period of the drift [ticks]."""
    light_phase_rad: np.ndarray
    """float32 (R,) phase of the drift [rad]."""
    noise: np.ndarray
    """float32 (64, 64) smooth value noise in [−1, 1], tiled over the floor."""
    robot_box: RobotBox = RobotBox()
    """Size of every robot's marked body."""
    sensor_sigma: float = 6.0
    """Standard deviation of the camera's Gaussian pixel noise [0–255 levels]."""
    blur_px: float = 0.0
    """σ of the lens blur [px] applied before the noise (0: sharp, the default)."""

    @classmethod
    def create(cls, floor: Floor, *, seed: int, robot_box: RobotBox = RobotBox(),
               sensor_sigma: float = 6.0, blur_px: float = 0.0) -> Scene:
        """Dress ``floor`` for the camera; the same floor and seed give the same scene."""
        if sensor_sigma < 0:
            raise ValueError(f"sensor_sigma must be >= 0, got {sensor_sigma}")
        if blur_px < 0:
            raise ValueError(f"blur_px must be >= 0, got {blur_px}")
        rng = np.random.default_rng([seed, 0xCA3E])
        region, n_regions = _rooms(floor)
        walls, furniture, n_furniture = _obstacles(floor)

        floor_rgb = np.array([_muted(rng, FLOOR_COLOURS) for _ in range(n_regions)], np.float32).reshape(-1, 3)
        wall_rgb = np.array([_muted(rng, WALL_COLOURS) for _ in range(n_regions)], np.float32).reshape(-1, 3)
        furniture_rgb = np.array([_muted(rng, FURNITURE_COLOURS) for _ in range(n_furniture)],
                                 np.float32).reshape(-1, 3)
        furniture_height = rng.uniform(*FURNITURE_HEIGHT_M, n_furniture).astype(np.float32)

        height = np.zeros(floor.occupied.shape, np.float32)
        height[walls] = WALL_HEIGHT_M
        obstacle_rgb = np.zeros(floor.occupied.shape + (3,), np.float32)
        obstacle_rgb[walls] = wall_rgb[region[walls]]
        has_furniture = furniture >= 0
        height[has_furniture] = furniture_height[furniture[has_furniture]]
        obstacle_rgb[has_furniture] = furniture_rgb[furniture[has_furniture]]

        noise = rng.uniform(-1.0, 1.0, (NOISE_TILE_PX, NOISE_TILE_PX)).astype(np.float32)
        # Blur a tiled copy and keep the middle, so the texture wraps without seams.
        noise = cv2.GaussianBlur(np.tile(noise, (3, 3)), (0, 0), 1.2)[NOISE_TILE_PX:2 * NOISE_TILE_PX,
                                                                       NOISE_TILE_PX:2 * NOISE_TILE_PX].copy()
        noise /= max(float(np.abs(noise).max()), 1e-6)
        return cls(
            floor=floor, seed=seed, region=region, height_m=height, obstacle_rgb=obstacle_rgb,
            floor_rgb=floor_rgb, floor_kind=rng.integers(0, 3, n_regions).astype(np.int32),
            floor_tile_m=rng.uniform(0.08, 0.3, n_regions).astype(np.float32),
            floor_contrast=rng.uniform(0.08, 0.25, n_regions).astype(np.float32),
            light_gain=rng.uniform(0.6, 1.25, n_regions).astype(np.float32),
            light_swing=rng.uniform(0.05, 0.2, n_regions).astype(np.float32),
            light_period_ticks=rng.uniform(300.0, 1500.0, n_regions).astype(np.float32),
            light_phase_rad=rng.uniform(0.0, 2 * math.pi, n_regions).astype(np.float32),
            noise=noise, robot_box=robot_box, sensor_sigma=float(sensor_sigma), blur_px=float(blur_px))

    @property
    def n_regions(self) -> int:
        """Number of rooms."""
        return int(self.floor_rgb.shape[0])

    def light(self, region: np.ndarray, tick: int) -> np.ndarray:
        """Brightness factor of the light in ``region`` at ``tick`` (rooms differ; it drifts slowly)."""
        phase = 2.0 * math.pi * tick / self.light_period_ticks[region] + self.light_phase_rad[region]
        return self.light_gain[region] * (1.0 + self.light_swing[region] * np.sin(phase))

    def noise_at(self, a_m: np.ndarray, b_m: np.ndarray) -> np.ndarray:
        """The tiled value noise at surface coordinates (a, b) [m] (≥ 0 on the floor), nearest texel."""
        # The tile side is a power of two, so the wrap is a bit mask.
        ia = (np.asarray(a_m, np.float32) * np.float32(1.0 / NOISE_CELL_M)).astype(np.int32) & (NOISE_TILE_PX - 1)
        ib = (np.asarray(b_m, np.float32) * np.float32(1.0 / NOISE_CELL_M)).astype(np.int32) & (NOISE_TILE_PX - 1)
        return self.noise[ib, ia]

    def floor_shade(self, x_m: np.ndarray, y_m: np.ndarray, region: np.ndarray) -> np.ndarray:
        """Multiplicative pattern of the floor texture at world points in their regions."""
        x = np.asarray(x_m, np.float32)
        y = np.asarray(y_m, np.float32)
        inverse_tile = np.float32(1.0) / self.floor_tile_m[region]
        kind = self.floor_kind[region]
        u, v = x * inverse_tile, y * inverse_tile
        fine = self.noise_at(x * 3.0, y * 3.0)
        grout = np.minimum(u - np.floor(u), v - np.floor(v)) < 0.06
        # A fixed brightness per plank, from the noise texture.
        plank = self.noise[v.astype(np.int32) & (NOISE_TILE_PX - 1), 0] * 0.5
        carpet = 0.3 * self.noise_at(x, y)
        pattern = np.where(kind == TILES, np.float32(0.3) * fine - np.float32(2.0) * grout,
                           np.where(kind == PLANKS, plank + np.float32(0.4) * fine, carpet + np.float32(0.9) * fine))
        return 1.0 + self.floor_contrast[region] * pattern


def _muted(rng: np.random.Generator, family: ColourFamily) -> np.ndarray:
    """A random colour of ``family`` (0–255 floats)."""
    lo, hi = family.hue_deg
    hue_deg = rng.uniform(lo, hi if hi > lo else hi + 360.0) % 360.0
    hsv = np.array([[[hue_deg, rng.uniform(*family.saturation), rng.uniform(*family.value)]]], np.float32)
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)[0, 0].astype(np.float32) * 255.0


def _rooms(floor: Floor) -> tuple[np.ndarray, int]:
    """Region id per cell: the pieces of free space once doorways close, grown over every cell."""
    free = (~floor.occupied).astype(np.uint8)
    radius = max(1, int(round(DOORWAY_CLOSE_M / floor.cell_m)))
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
    cores = cv2.erode(free, kernel, borderValue=0)
    n, labels = cv2.connectedComponents(cores, connectivity=4)
    if n <= 1:  # nothing survives the erosion: one room
        return np.zeros(floor.occupied.shape, np.int32), 1
    # Every cell takes the label of the nearest core cell.
    _, nearest = cv2.distanceTransformWithLabels((cores == 0).astype(np.uint8), cv2.DIST_L2, 5,
                                                 labelType=cv2.DIST_LABEL_PIXEL)
    core_labels = labels[cores > 0]  # in the raster order distanceTransformWithLabels numbers them
    region = core_labels[nearest - 1] - 1
    return region.astype(np.int32), n - 1


def _obstacles(floor: Floor) -> tuple[np.ndarray, np.ndarray, int]:
    """(walls mask, furniture id per cell or −1, furniture count)."""
    occupied = floor.occupied.astype(np.uint8)
    n, labels = cv2.connectedComponents(occupied, connectivity=8)
    border = np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]]))
    border = border[border > 0]
    walls = np.isin(labels, border)
    inner = [k for k in range(1, n) if k not in set(border.tolist())]
    lookup = np.full(n, -1, np.int32)
    lookup[inner] = np.arange(len(inner), dtype=np.int32)
    furniture = np.where(floor.occupied & ~walls, lookup[labels], -1).astype(np.int32)
    return walls, furniture, len(inner)
