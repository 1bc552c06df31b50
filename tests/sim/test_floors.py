"""Floor plans: the office generator, ROS map loading, the registry, start poses."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from agora.sim.floors import (
    Floor,
    floor_from_spec,
    free_space_mask,
    generate_floor,
    load_floor,
    register_floor_generator,
    start_poses,
)

# The project's shared/ folder lies beside the checkout (as it does for CI's clone).
SHARED_FLOORS = Path(__file__).resolve().parents[2].parent / "shared" / "floors"


@pytest.fixture
def tb3_sandbox() -> Path:
    path = SHARED_FLOORS / "tb3_sandbox.pgm"
    if not path.exists():
        pytest.skip(f"the shared floor plans are not beside this checkout ({SHARED_FLOORS})")
    return path
ROBOT_RADIUS_M = 0.06


def ascii_floor(art: str, *, cell_m: float) -> Floor:
    """'#' occupied, '.' free; the top line is the largest y."""
    rows = [line.strip() for line in art.strip().splitlines()]
    grid = np.array([[ch == "#" for ch in row] for row in rows], dtype=bool)
    return Floor(name="ascii", occupied=grid[::-1], cell_m=cell_m)


def test_same_seed_gives_the_same_floor_and_different_seeds_differ() -> None:
    floors = [generate_floor(np.random.default_rng(7)) for _ in range(3)]
    for other in floors[1:]:
        assert np.array_equal(floors[0].occupied, other.occupied)
    different = generate_floor(np.random.default_rng(8))
    assert not np.array_equal(floors[0].occupied, different.occupied)
    assert floors[0].size_cells == 504
    assert floors[0].size_m == pytest.approx(10.08)


@pytest.mark.parametrize("seed, name", [(0, "office"), (1, "office"), (2, "office"), (3, "office"), (4, "office"),
                                        (0, "office-large"), (1, "office-large")])
def test_every_room_is_reachable_for_the_robot_disc(seed: int, name: str) -> None:
    floor = floor_from_spec(name, np.random.default_rng(seed))
    passable = free_space_mask(floor, ROBOT_RADIUS_M).astype(np.uint8)
    n_labels, _ = cv2.connectedComponents(passable, connectivity=4)
    assert n_labels - 1 == 1  # one connected free space: every room reaches every other
    # ... and it really is an office: walls split it into rooms.
    closed_doors = free_space_mask(floor, 0.42)  # wider than any door.astype(np.uint8)
    n_parts, _ = cv2.connectedComponents(closed_doors, connectivity=4)
    assert n_parts - 1 >= 3
    assert 0.5 < floor.free_fraction < 0.95
    assert floor.occupied[0].all() and floor.occupied[-1].all()
    assert floor.occupied[:, 0].all() and floor.occupied[:, -1].all()


def test_is_free_disc_against_a_wall() -> None:
    floor = ascii_floor(
        """
        ######
        #....#
        #....#
        #....#
        #....#
        ######
        """,
        cell_m=0.1,
    )
    assert floor.is_free_disc(0.3, 0.3, 0.199)  # nearly touches the walls, does not overlap them
    assert not floor.is_free_disc(0.3, 0.3, 0.21)
    assert floor.is_free_disc(0.15, 0.45, 0.049)  # in a corner
    assert not floor.is_free_disc(0.15, 0.3, 0.1)
    assert not floor.is_free_disc(-1.0, 0.3, 0.05)  # outside the floor


def test_tb3_sandbox_loads_at_its_true_size_with_unknown_as_occupied(tb3_sandbox: Path) -> None:
    path = tb3_sandbox
    floor = load_floor(path)
    assert floor.name == "tb3_sandbox"
    assert floor.cell_m == 0.02
    assert floor.size_cells % 28 == 0
    assert 19.2 <= floor.size_m < 19.2 + 28 * 0.02  # 384 px * 0.05 m, padded to the 28-cell grid
    assert floor.occupied[:, 960:].all() and floor.occupied[960:, :].all()  # the padding
    image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    height = image.shape[0]
    for value, expected in ((205, True), (254, False), (0, True)):
        rows, cols = np.nonzero(image == value)
        assert rows.size > 0
        pick = rows.size // 2
        x_m = (cols[pick] + 0.5) * 0.05
        y_m = (height - 1 - rows[pick] + 0.5) * 0.05  # image top is +y
        assert floor.occupied[int(y_m / 0.02), int(x_m / 0.02)] == expected, value


def test_image_without_yaml_needs_a_resolution(tmp_path: Path) -> None:
    image = np.full((20, 30), 254, dtype=np.uint8)
    image[:, 10] = 0  # a thin wall, one pixel wide
    image[0, :] = 0  # top row occupied: must land at the largest y
    path = tmp_path / "plan.png"
    cv2.imwrite(str(path), image)
    with pytest.raises(ValueError, match="m_per_px"):
        load_floor(path)
    fine = load_floor(path, m_per_px=0.01)  # downsampled 2:1, the 1-px wall must survive
    assert fine.size_cells == 28
    assert fine.occupied[:10, 5].all() and not fine.occupied[:9, 4].any()
    assert fine.occupied[9, :15].all() and not fine.occupied[8, :5].any()


def test_the_larger_office_has_twice_the_area_of_the_default():
    large = floor_from_spec("office-large", np.random.default_rng(0))
    assert (large.name, large.size_cells) == ("office-large", 728)
    assert large.size_m ** 2 > 2 * generate_floor(np.random.default_rng(0)).size_m ** 2


def test_registry_selects_generators_by_name_and_refuses_duplicates(tb3_sandbox: Path) -> None:
    rng = np.random.default_rng(0)
    open_floor = floor_from_spec("open", rng)
    assert open_floor.name == "open"
    assert free_space_mask(open_floor, ROBOT_RADIUS_M).mean() > 0.9
    assert floor_from_spec("", np.random.default_rng(3)).name == "office"
    assert floor_from_spec(str(tb3_sandbox), rng).name == "tb3_sandbox"
    with pytest.raises(ValueError, match="already registered"):
        register_floor_generator("office", generate_floor)
    with pytest.raises(ValueError, match="office"):
        floor_from_spec("no-such-floor", rng)


def test_start_poses_are_free_apart_and_seeded() -> None:
    floor = generate_floor(np.random.default_rng(5))
    runs = [start_poses(floor, 8, np.random.default_rng(11), radius_m=ROBOT_RADIUS_M) for _ in range(3)]
    assert runs[0] == runs[1] == runs[2]
    assert runs[0] != start_poses(floor, 8, np.random.default_rng(12), radius_m=ROBOT_RADIUS_M)
    poses = runs[0]
    assert len(poses) == 8
    for i, a in enumerate(poses):
        assert floor.is_free_disc(a.x_m, a.y_m, 0.15)
        for b in poses[i + 1 :]:
            assert math.hypot(a.x_m - b.x_m, a.y_m - b.y_m) >= 0.3


def test_start_poses_refuse_an_impossible_request() -> None:
    tiny = Floor(name="tiny", occupied=np.pad(np.zeros((32, 32), bool), 4, constant_values=True))  # 0.64 m inside
    with pytest.raises(ValueError, match="cannot place"):
        start_poses(tiny, 10, np.random.default_rng(0), radius_m=ROBOT_RADIUS_M)


def test_robots_deployed_together_start_near_each_other_and_a_crowd_still_fits() -> None:
    floor = generate_floor(np.random.default_rng(1))
    poses = start_poses(floor, 4, np.random.default_rng(1), radius_m=0.06, clearance_m=0.3, together_m=1.5)
    assert max(math.dist((p.x_m, p.y_m), (poses[0].x_m, poses[0].y_m)) for p in poses) <= 1.5
    crowd = start_poses(floor, 8, np.random.default_rng(1), radius_m=0.06, clearance_m=0.3, together_m=1.5)
    assert len(crowd) == 8
    assert min(math.dist((a.x_m, a.y_m), (b.x_m, b.y_m)) for i, a in enumerate(crowd) for b in crowd[i + 1:]) >= 0.6
