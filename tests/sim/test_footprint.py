"""The ideal footprint sensor: geometry of the seen ground and occlusion."""

from __future__ import annotations

import math

import numpy as np

from agora.robot_core.geometry import Pose
from agora.sim.floors import Floor, generate_open_floor
from agora.sim.footprint import footprint_reading

NEAR_M, FAR_M, FOV_RAD = 0.22, 0.44, 0.5236


def ascii_floor(art: str, *, cell_m: float) -> Floor:
    """'#' occupied, '.' free; the top line is the largest y."""
    rows = [line.strip() for line in art.strip().splitlines()]
    grid = np.array([[ch == "#" for ch in row] for row in rows], dtype=bool)
    return Floor(name="ascii", occupied=grid[::-1], cell_m=cell_m)


def read(floor: Floor, pose: Pose) -> tuple[np.ndarray, np.ndarray]:
    return footprint_reading(floor, pose, near_m=NEAR_M, far_m=FAR_M, fov_rad=FOV_RAD)


def test_footprint_lies_between_near_and_far_within_the_fov() -> None:
    floor = generate_open_floor(np.random.default_rng(0), size_cells=100)
    points, occupied = read(floor, Pose(x_m=1.0, y_m=1.0, theta_rad=2.0))
    assert points.dtype == np.float32 and points.shape[1] == 2
    assert occupied.dtype == bool and occupied.shape == (points.shape[0],)
    ranges = np.hypot(points[:, 0], points[:, 1])
    bearings = np.arctan2(points[:, 1], points[:, 0])
    assert ranges.min() >= NEAR_M - 1e-6 and ranges.max() <= FAR_M + 1e-6
    assert np.abs(bearings).max() <= FOV_RAD / 2 + 1e-6
    assert ranges.min() < NEAR_M + 0.02 and ranges.max() > FAR_M - 0.02  # covers the whole band
    assert np.abs(bearings).max() > FOV_RAD / 2 - 1e-3
    # About one sample per cell of the footprint's area, all free on an open floor.
    area_cells = 0.5 * FOV_RAD * (FAR_M**2 - NEAR_M**2) / floor.cell_m**2
    assert 0.8 * area_cells < points.shape[0] < 2.5 * area_cells
    assert not occupied.any()


def test_a_wall_in_view_hides_what_is_behind_it() -> None:
    # 0.05 m cells; the robot at x = 0.125 looks along +x at a wall at x = 0.40..0.45.
    floor = ascii_floor(
        """
        ############
        #..........#
        #..........#
        #..........#
        #.......#..#
        #.......#..#
        #.......#..#
        #.......#..#
        #..........#
        #..........#
        #..........#
        ############
        """,
        cell_m=0.05,
    )
    pose = Pose(x_m=0.125, y_m=0.35, theta_rad=0.0)
    points, occupied = read(floor, pose)
    world_x = pose.x_m + points[:, 0]
    world_y = pose.y_m + points[:, 1]
    blocked = (world_y > 0.2) & (world_y < 0.4)  # rays that meet the wall
    assert occupied[blocked].any()
    assert np.all(world_x[blocked] < 0.45 + 1e-6)  # nothing seen behind the wall
    assert np.all(world_x[blocked & ~occupied] < 0.40)
    # Rays that miss the wall see free ground all the way out to the far range.
    clear = (world_y > 0.45) | (world_y < 0.15)
    assert clear.any() and not occupied[clear].any()
    assert world_x[clear].max() > pose.x_m + FAR_M * math.cos(FOV_RAD / 2) - 0.02


def test_a_wall_nearer_than_the_near_range_hides_the_footprint() -> None:
    floor = generate_open_floor(np.random.default_rng(0), size_cells=100)
    points, _ = read(floor, Pose(x_m=floor.size_m - 0.08 - 0.1, y_m=1.0, theta_rad=0.0))
    assert points.shape == (0, 2)


def test_ground_outside_the_floor_is_occupied() -> None:
    floor = Floor(name="no-walls", occupied=np.zeros((50, 50), dtype=bool))
    pose = Pose(x_m=floor.size_m - 0.3, y_m=0.5, theta_rad=0.0)  # looks off the edge at 0.3 m
    points, occupied = read(floor, pose)
    world_x = pose.x_m + points[:, 0]
    assert occupied[world_x >= floor.size_m].all()
    assert not occupied[world_x < floor.size_m - 0.03].any()
    assert world_x.max() < floor.size_m + 0.03  # occluded past the first outside sample
