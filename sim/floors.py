"""Floor plans for the simulator: a seeded office generator and ROS map loading.

The thesis's experiments run on a 504 x 504 cell (≈ 10 m) indoor floor with
0.02 m cells (section 2.2.4, experiments in 4.3 and 5.3). ``generate_floor``
makes office-like floors of that kind (rooms with doors off a corridor,
furniture inside the rooms); ``load_floor`` reads real floor plans in the ROS
map_server format (PGM/PNG + YAML), as users of ROS maps expect.

Grid convention: ``occupied[iy, ix]``, ``ix = floor(x_m / cell_m)``,
``iy = floor(y_m / cell_m)``, origin at the grid corner, x right, y up.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from itertools import pairwise
from pathlib import Path

import cv2
import numpy as np

from agora.robot_core.geometry import Pose
from agora.schemas import defaults
from agora.sim.ros_map import MapYaml, free_pixels, read_map_yaml

CELL_M = defaults.CELL_M
LOCAL_GRID_STEP_CELLS = defaults.STEP_CELLS
"""Loaded floors are padded to a multiple of the local-map grid step (table 2.1)."""
MIN_DOOR_M = 0.4


@dataclass(frozen=True, eq=False)
class Floor:
    """Ground truth of a square floor. Compared by identity: compare ``occupied`` arrays."""

    name: str
    """Generator name or file stem."""
    occupied: np.ndarray
    """bool [iy, ix], True where the floor is blocked; read-only."""
    cell_m: float = CELL_M
    """Side of one cell [m]."""
    origin_m: tuple[float, float] = (0.0, 0.0)
    """Map-frame position of the grid's lower-left corner [m] (a ROS map's ``origin``); the
    simulation runs in grid coordinates, exported maps carry this."""

    def __post_init__(self) -> None:
        occupied = np.array(self.occupied, dtype=bool, copy=True)
        if occupied.ndim != 2 or occupied.shape[0] != occupied.shape[1] or occupied.size == 0:
            raise ValueError(f"floor {self.name!r}: occupied must be a non-empty square array")
        if not self.cell_m > 0:
            raise ValueError(f"floor {self.name!r}: cell_m must be > 0")
        occupied.setflags(write=False)
        object.__setattr__(self, "occupied", occupied)

    @property
    def size_cells(self) -> int:
        """Side of the square floor [cells]."""
        return int(self.occupied.shape[0])

    @property
    def size_m(self) -> float:
        """Side of the square floor [m]."""
        return self.size_cells * self.cell_m

    @property
    def free_fraction(self) -> float:
        """Fraction of cells that are free."""
        return float(1.0 - self.occupied.mean())

    def is_free_disc(self, x_m: float, y_m: float, radius_m: float) -> bool:
        """True if a disc touches no occupied cell and lies inside the floor.

        A cell counts as touched when its nearest point is strictly closer than
        ``radius_m`` to the centre, so a disc may rest against a wall.
        """
        c = self.cell_m
        n = self.size_cells
        if x_m - radius_m < 0.0 or y_m - radius_m < 0.0:
            return False
        if x_m + radius_m > n * c or y_m + radius_m > n * c:
            return False
        ix0, ix1 = int(math.floor((x_m - radius_m) / c)), int(math.floor((x_m + radius_m) / c))
        iy0, iy1 = int(math.floor((y_m - radius_m) / c)), int(math.floor((y_m + radius_m) / c))
        ix0, iy0 = max(ix0, 0), max(iy0, 0)
        ix1, iy1 = min(ix1, n - 1), min(iy1, n - 1)
        window = self.occupied[iy0 : iy1 + 1, ix0 : ix1 + 1]
        if not window.any():
            return True
        xs = np.arange(ix0, ix1 + 1) * c
        ys = np.arange(iy0, iy1 + 1) * c
        dx = np.clip(x_m, xs, xs + c) - x_m
        dy = np.clip(y_m, ys, ys + c) - y_m
        dist2 = dy[:, None] ** 2 + dx[None, :] ** 2
        return not bool(np.any(window & (dist2 < radius_m * radius_m)))


def free_space_mask(floor: Floor, radius_m: float) -> np.ndarray:
    """bool [iy, ix]: True where a disc of ``radius_m`` centred on the cell centre is free.

    Agrees with ``Floor.is_free_disc`` at cell centres (same strict-touch rule).
    """
    c = floor.cell_m
    reach = int(math.ceil(radius_m / c)) + 1
    offsets = np.arange(-reach, reach + 1)
    gap = np.maximum(np.abs(offsets) - 0.5, 0.0) * c
    kernel = (gap[:, None] ** 2 + gap[None, :] ** 2 < radius_m * radius_m).astype(np.uint8)
    blocked = cv2.dilate(floor.occupied.astype(np.uint8), kernel, borderValue=0) > 0
    centres = (np.arange(floor.size_cells) + 0.5) * c
    inside = (centres - radius_m >= 0.0) & (centres + radius_m <= floor.size_m)
    return ~blocked & inside[:, None] & inside[None, :]


# --- office generator --------------------------------------------------------


def _split(rng: np.random.Generator, lo: int, hi: int, parts: int, wall: int) -> list[tuple[int, int]]:
    """Split [lo, hi) into ``parts`` intervals separated by walls of ``wall`` cells."""
    width = (hi - lo - (parts - 1) * wall) / parts
    jitter = int(width * 0.2)
    cuts = [lo]
    for k in range(1, parts):
        cuts.append(int(lo + k * (width + wall) - wall + rng.integers(-jitter, jitter + 1)))
    spans = []
    for k in range(parts):
        start = cuts[k] if k == 0 else cuts[k] + wall
        end = cuts[k + 1] if k + 1 < parts else hi
        spans.append((start, end))
    return spans


def _door_interval(rng: np.random.Generator, lo: int, hi: int, door: int, margin: int) -> tuple[int, int]:
    start = int(rng.integers(lo + margin, max(lo + margin, hi - margin - door) + 1))
    return start, start + door


def _place_furniture(rng: np.random.Generator, occupied: np.ndarray, room: tuple[int, int, int, int], *,
                     keep: int) -> None:
    """Up to three blocks in the room (y0, y1, x0, x1), each ``keep`` cells clear of the walls and of each other."""
    y0, y1, x0, x1 = room
    placed: list[tuple[int, int, int, int]] = []
    for _ in range(int(rng.integers(0, 4))):
        for _attempt in range(20):
            h = int(rng.integers(10, 36))
            w = int(rng.integers(10, 36))
            fy0_hi, fx0_hi = y1 - keep - h, x1 - keep - w
            if fy0_hi < y0 + keep or fx0_hi < x0 + keep:
                break
            fy0 = int(rng.integers(y0 + keep, fy0_hi + 1))
            fx0 = int(rng.integers(x0 + keep, fx0_hi + 1))
            box = (fy0, fy0 + h, fx0, fx0 + w)
            if all(
                box[0] >= p[1] + keep or p[0] >= box[1] + keep
                or box[2] >= p[3] + keep or p[2] >= box[3] + keep
                for p in placed
            ):
                placed.append(box)
                occupied[box[0] : box[1], box[2] : box[3]] = True
                break


def generate_floor(rng: np.random.Generator, *, size_cells: int = 504, cell_m: float = CELL_M) -> Floor:
    """A seeded office-like floor: outer walls, a corridor, rooms with doors, furniture.

    Rooms are laid out in one or two rows on each side of a straight corridor;
    every room has a door (≥ 0.4 m) towards the corridor, some have doors to
    their neighbours, and furniture blocks keep ≥ 0.3 m from walls and from
    each other, so every room is reachable by a robot of radius 0.06 m.
    """
    if size_cells < 200:
        raise ValueError(f"size_cells must be >= 200 for an office floor, got {size_cells}")
    scale = size_cells / 504
    wall = int(rng.integers(3, 6))
    door_min = int(math.ceil(MIN_DOOR_M / cell_m))
    margin = wall + 4
    keep_m = 0.3
    keep = int(math.ceil(keep_m / cell_m))

    free = np.zeros((size_cells, size_cells), dtype=bool)
    lo, hi = wall, size_cells - wall
    corridor_w = int(rng.integers(int(50 * scale), int(70 * scale) + 1))
    mid = (lo + hi) // 2 + int(rng.integers(-int(60 * scale), int(60 * scale) + 1))
    c0, c1 = mid - corridor_w // 2, mid - corridor_w // 2 + corridor_w
    free[c0:c1, lo:hi] = True

    rooms: list[tuple[int, int, int, int]] = []  # (y0, y1, x0, x1) interiors

    def carve_side(y_lo: int, y_hi: int, toward_corridor: int) -> None:
        # toward_corridor: +1 if the corridor lies at larger y, -1 if at smaller y.
        height = y_hi - y_lo
        n_rows = 2 if height >= int(190 * scale) and rng.random() < 0.6 else 1
        row_spans = _split(rng, y_lo, y_hi, n_rows, wall)
        if toward_corridor == 1:
            row_spans = row_spans[::-1]  # nearest the corridor first
        previous: list[tuple[int, int]] = []
        prev_row: tuple[int, int] | None = None
        for ry0, ry1 in row_spans:
            n_cols = int(rng.integers(2, 5))
            col_spans = _split(rng, lo, hi, n_cols, wall)
            for x0, x1 in col_spans:
                free[ry0:ry1, x0:x1] = True
                rooms.append((ry0, ry1, x0, x1))
                door = int(rng.integers(door_min + 5, door_min + 21))
                if prev_row is None:
                    dx0, dx1 = _door_interval(rng, x0, x1, door, 4)
                    gap = (ry1, c0) if toward_corridor == 1 else (c1, ry0)
                else:
                    # Door into the nearer-row room sharing the longest stretch of wall.
                    overlaps = [(min(x1, b) - max(x0, a), a, b) for a, b in previous]
                    _, a, b = max(overlaps)
                    dx0, dx1 = _door_interval(rng, max(x0, a), min(x1, b), door, 4)
                    gap = (ry1, prev_row[0]) if toward_corridor == 1 else (prev_row[1], ry0)
                free[gap[0] : gap[1], dx0:dx1] = True
            for (_, x1), (nx0, _) in pairwise(col_spans):
                if rng.random() < 0.4:
                    door = int(rng.integers(door_min + 5, door_min + 16))
                    dy0, dy1 = _door_interval(rng, ry0, ry1, door, margin)
                    free[dy0:dy1, x1:nx0] = True
            previous = col_spans
            prev_row = (ry0, ry1)

    carve_side(lo, c0 - wall, +1)
    carve_side(c1 + wall, hi, -1)

    occupied = ~free
    for room in rooms:
        _place_furniture(rng, occupied, room, keep=keep)
    if rng.random() < 0.5:  # corridor running north-south instead of east-west
        occupied = occupied.T
    return Floor(name="office", occupied=occupied, cell_m=cell_m)


def generate_open_floor(rng: np.random.Generator, *, size_cells: int = 504, cell_m: float = CELL_M) -> Floor:
    """An empty square with outer walls (4 cells thick); ``rng`` is unused."""
    del rng
    occupied = np.ones((size_cells, size_cells), dtype=bool)
    occupied[4:-4, 4:-4] = False
    return Floor(name="open", occupied=occupied, cell_m=cell_m)


# --- ROS map_server floors ---------------------------------------------------


def load_floor(path: str | Path, *, m_per_px: float | None = None, cell_m: float = CELL_M) -> Floor:
    """Load a floor plan as ground truth, ROS map_server style (``agora.sim.ros_map``).

    ``path`` is a map_server YAML (its ``image`` is read relative to it; resolution,
    origin, negate, thresholds and mode are honoured), or an image whose sibling
    ``<stem>.yaml`` gives them, or a bare image with ``m_per_px``. ``m_per_px``
    overrides the YAML's resolution. Every pixel that is not free (unknown
    included) is occupied. Cells are sampled at their centres when upsampling and
    max-pooled when downsampling, so thin walls survive. Rows are flipped so the
    image top is +y; the floor keeps the YAML's origin (the map-frame position of
    its lower-left corner), which exported maps carry. The grid is still padded
    with occupied cells (right and top) to a square whose side is a multiple of
    28 cells: the aggregator's grid is square.
    """
    path = Path(path)
    if path.suffix.lower() in (".yaml", ".yml"):
        meta = read_map_yaml(path)
    elif path.with_suffix(".yaml").exists():
        meta = read_map_yaml(path.with_suffix(".yaml"), image_path=path)
    elif m_per_px is not None:
        meta = MapYaml(image=path, resolution_m=float(m_per_px))
    else:
        raise ValueError(f"floor {path}: no resolution; pass m_per_px or add {path.stem}.yaml with 'resolution:'")
    if m_per_px is not None:
        meta = replace(meta, resolution_m=float(m_per_px))
    if not meta.resolution_m > 0:
        raise ValueError(f"floor {path}: resolution must be > 0, got {meta.resolution_m}")
    if meta.origin_yaw_rad != 0.0:
        raise ValueError(f"floor {path}: a rotated origin (yaw {meta.origin_yaw_rad}) is not supported")
    image = cv2.imread(str(meta.image), cv2.IMREAD_GRAYSCALE)
    if image is None:
        raise ValueError(f"cannot read floor image {meta.image}")
    occupied_px = ~free_pixels(image, meta)[::-1]  # image row 0 is the top: +y
    cells = _resample(occupied_px, resolution_m=meta.resolution_m, cell_m=cell_m)
    ny, nx = cells.shape
    step = LOCAL_GRID_STEP_CELLS
    side = int(math.ceil(max(ny, nx) / step)) * step
    padded = np.ones((side, side), dtype=bool)
    padded[:ny, :nx] = cells
    return Floor(name=meta.image.stem, occupied=padded, cell_m=cell_m, origin_m=meta.origin_m)


def _resample(occupied_px: np.ndarray, *, resolution_m: float, cell_m: float) -> np.ndarray:
    """Pixels of ``resolution_m`` to cells of ``cell_m``: max-pooled when shrinking, nearest when growing."""
    h_px, w_px = occupied_px.shape
    ny = int(round(h_px * resolution_m / cell_m))
    nx = int(round(w_px * resolution_m / cell_m))
    if resolution_m < cell_m:
        # Max-pool: a cell is occupied if any pixel in it is.
        cells = np.zeros((ny, nx), dtype=bool)
        py, px = np.nonzero(occupied_px)
        cy = np.minimum((py * resolution_m / cell_m).astype(np.int64), ny - 1)
        cx = np.minimum((px * resolution_m / cell_m).astype(np.int64), nx - 1)
        cells[cy, cx] = True
        return cells
    # Nearest: the pixel under each cell centre (cv2.resize INTER_NEAREST, made exact).
    sy = np.minimum(((np.arange(ny) + 0.5) * cell_m / resolution_m).astype(np.int64), h_px - 1)
    sx = np.minimum(((np.arange(nx) + 0.5) * cell_m / resolution_m).astype(np.int64), w_px - 1)
    return occupied_px[np.ix_(sy, sx)]


# --- registry ---------------------------------------------------------------

FloorGenerator = Callable[[np.random.Generator], Floor]
_GENERATORS: dict[str, FloorGenerator] = {}
DEFAULT_FLOOR = defaults.FLOOR


def register_floor_generator(name: str, generator: FloorGenerator) -> None:
    """Make ``generator`` selectable by ``name`` in ``floor_from_spec``; names are unique."""
    if name in _GENERATORS:
        raise ValueError(f"a floor generator named {name!r} is already registered")
    _GENERATORS[name] = generator


def floor_generator_names() -> list[str]:
    """Registered generator names, sorted."""
    return sorted(_GENERATORS)


LARGE_OFFICE_CELLS = 728
"""The larger office's side: 14.56 m, about twice the default office's area (with 8 robots
the area bar of table 5.5 applies on a floor they do not fill)."""


def generate_large_floor(rng: np.random.Generator) -> Floor:
    """``generate_floor`` on ``LARGE_OFFICE_CELLS``: the same layout, its rooms and corridor 1.44 times wider."""
    return replace(generate_floor(rng, size_cells=LARGE_OFFICE_CELLS), name="office-large")


register_floor_generator("office", generate_floor)
register_floor_generator("office-large", generate_large_floor)
register_floor_generator("open", generate_open_floor)


def floor_from_spec(spec: str, rng: np.random.Generator) -> Floor:
    """A registered generator's floor by name (``""`` = ``"office"``), else an image file path."""
    name = spec or DEFAULT_FLOOR
    if name in _GENERATORS:
        return _GENERATORS[name](rng)
    if Path(name).is_file():
        return load_floor(name)
    raise ValueError(
        f"floor {spec!r} is neither a registered generator ({', '.join(floor_generator_names())}) "
        "nor a map file (a map_server YAML or an image)"
    )


def start_poses(
    floor: Floor, n: int, rng: np.random.Generator, *, radius_m: float, clearance_m: float = 0.15,
    together_m: float | None = None,
) -> list[Pose]:
    """``n`` free start poses (cell centres, random headings), pairwise ≥ 2·clearance apart.

    Each pose has a disc of ``max(radius_m, clearance_m)`` free of walls.
    Chosen greedily in a seeded random order, so deterministic for a seed;
    raises ValueError when the greedy pick cannot place ``n`` robots.
    together_m: deploy the robots together, every one within this distance of the first
    (None: anywhere on the floor); where that many robots do not fit (walls, a crowd),
    the distance grows by half until they do.
    """
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    if together_m is not None:
        while True:
            try:
                return _place(floor, n, rng, radius_m=radius_m, clearance_m=clearance_m, together_m=together_m)
            except ValueError:
                if together_m > floor.size_cells * floor.cell_m:
                    raise
                together_m *= 1.5
    return _place(floor, n, rng, radius_m=radius_m, clearance_m=clearance_m, together_m=None)


def _place(floor: Floor, n: int, rng: np.random.Generator, *, radius_m: float, clearance_m: float,
           together_m: float | None) -> list[Pose]:
    """The greedy pick of ``start_poses``."""
    mask = free_space_mask(floor, max(radius_m, clearance_m))
    iy, ix = np.nonzero(mask)
    order = rng.permutation(iy.size)
    xs = (ix[order] + 0.5) * floor.cell_m
    ys = (iy[order] + 0.5) * floor.cell_m
    min_gap2 = (2.0 * clearance_m) ** 2
    poses: list[Pose] = []
    while len(poses) < n:
        if xs.size == 0:
            raise ValueError(
                f"cannot place {n} robots {2 * clearance_m:.2f} m apart on floor {floor.name!r} "
                f"(placed {len(poses)})"
            )
        x, y = float(xs[0]), float(ys[0])
        poses.append(Pose(x_m=x, y_m=y, theta_rad=float(rng.uniform(-math.pi, math.pi))))
        keep = (xs - x) ** 2 + (ys - y) ** 2 >= min_gap2
        if together_m is not None:
            first = poses[0]
            keep &= (xs - first.x_m) ** 2 + (ys - first.y_m) ** 2 <= together_m ** 2
        xs, ys = xs[keep], ys[keep]
    return poses
