"""Same answers (issue 28, point 7) for the per-request helpers of the second speed-up round: each gives what the
code it stands in for gives, on the recorded local maps and on random grids, including the edge cases a whole
reply rarely reaches (poses beyond the map, targets nothing can view, walls at the grid's edge)."""

from __future__ import annotations

import dataclasses
import zlib
from collections import deque
from pathlib import Path

import msgpack
import numpy as np
import pytest

from agora.robot_core._reference import accurate as old_accurate
from agora.robot_core._reference import astar as old_astar
from agora.robot_core._reference import route as old_route
from agora.robot_core.geometry import Pose
from agora.robot_core.local_map import LocalMap, MapGeometry
from agora.robot_core.motion import params_from_text
from agora.robot_core.planning import astar, route
from agora.robot_core.planning.clearance import ClearanceMap
from agora.robot_core.planning.select import LOCAL_ACCURATE_LIMITS, target_planner
from agora.robot_core.planning.terrain import DIAGONAL, ORTHOGONAL, UNREACHED, distances_from
from agora.robot_core.view import ViewCounter, footprint_rays, unmapped_in_view
from agora.robot_core.wire import pose_of
from agora.schemas.codec import decode
from agora.schemas.compute import ProfitRequest

FIXTURE = Path(__file__).parent / "data" / "profit_requests.msgpack.zlib"
REQUESTS = [r for r in (decode(blob, ProfitRequest) for blob in msgpack.unpackb(zlib.decompress(FIXTURE.read_bytes())))
            if r.behaviour == "LOCAL_AREA_EXPLORATION"][::6]


def _local_map(request: ProfitRequest) -> LocalMap:
    return LocalMap.from_base(MapGeometry(*request.geometry), tuple(request.local_index), request.local_cells)


@pytest.mark.parametrize("n", range(len(REQUESTS)))
def test_the_view_counter_counts_what_unmapped_in_view_counts(n):
    request = REQUESTS[n]
    local = _local_map(request)
    motion = params_from_text(request.robot_toml)
    rays = footprint_rays(motion.camera_near_m, motion.camera_far_m, motion.camera_fov_rad, local.geometry.cell_m)
    counter = ViewCounter(local, rays)
    rng = np.random.default_rng(n)
    ix0, iy0 = local.geometry.origin_cells(local.index)
    side_m = local.geometry.local_cells * local.geometry.cell_m
    counts = []
    for _ in range(60):
        # Poses inside, near and beyond the map's edges (a view there sees part of the map or none of it).
        pose = Pose(ix0 * local.geometry.cell_m + rng.uniform(-0.5, side_m + 0.5),
                    iy0 * local.geometry.cell_m + rng.uniform(-0.5, side_m + 0.5), rng.uniform(-np.pi, np.pi))
        counts.append(unmapped_in_view(local, pose, rays))
        assert counter.unmapped(pose) == counts[-1], pose
    assert max(counts) > 0 and min(counts) == 0  # the poses reach both views that count and views that do not


@pytest.mark.parametrize("n", range(len(REQUESTS)))
def test_the_target_planner_plans_what_the_old_planner_plans(n):
    request = REQUESTS[n]
    local = _local_map(request)
    motion = params_from_text(request.robot_toml)
    clearance = ClearanceMap(local, radius_m=motion.body_radius_m)
    rng = np.random.default_rng(100 + n)
    pose = pose_of(request.pose)
    targets = [(pose.x_m + float(dx), pose.y_m + float(dy)) for dx, dy in rng.uniform(-1.2, 1.2, size=(40, 2))]
    planner = target_planner("accurate", pose, motion, leeway_m=request.view_leeway_m, is_clear=clearance.is_clear)
    planner.screen(targets[::2])  # half screened together, half one by one on demand
    plans = []
    for target in targets:
        old = old_accurate.plan_view_accurate(pose, target, motion, leeway_m=request.view_leeway_m,
                                              is_clear=clearance.is_clear, **LOCAL_ACCURATE_LIMITS)
        new = planner.plan(target)
        assert (None if new is None else dataclasses.astuple(new)) == \
            (None if old is None else dataclasses.astuple(old)), target
        plans.append(new)
    assert any(p is None for p in plans) and any(p is not None and p.moves for p in plans)


def test_inflate_and_coarse_blocks_match_the_old_ones_on_random_grids():
    rng = np.random.default_rng(3)
    for _ in range(200):
        shape = tuple(int(v) for v in rng.integers(1, 40, size=2))
        blocked = rng.random(shape) < rng.uniform(0.0, 0.2)
        r = int(rng.integers(0, 6))
        assert np.array_equal(astar.inflate(blocked, r), old_astar.inflate(blocked, r))
        step = int(rng.integers(1, 4))
        assert np.array_equal(route._coarsen(~blocked, step), old_route._coarsen(~blocked, step))


def test_string_pulling_matches_the_old_one_on_random_grids():
    rng = np.random.default_rng(4)
    checked = 0
    for _ in range(150):
        shape = tuple(int(v) for v in rng.integers(4, 30, size=2))
        passable = rng.random(shape) < 0.8
        free = np.argwhere(passable)
        if len(free) < 2:
            continue
        (sy, sx), (gy, gx) = free[rng.choice(len(free), size=2, replace=False)]
        path = astar.astar(passable, (int(sx), int(sy)), (int(gx), int(gy)))
        if path is None:
            continue
        assert path == old_astar.astar(passable, (int(sx), int(sy)), (int(gx), int(gy)))
        assert astar.smooth(path, passable) == old_astar.smooth(path, passable)
        a, b = path[0], path[-1]
        assert astar.line_of_sight(passable, a, b) == old_astar.line_of_sight(passable, a, b)
        checked += 1
    assert checked > 50


def _flood(passable: np.ndarray, start: tuple[int, int]) -> np.ndarray:
    """Breadth-first steps over 8 neighbours, a diagonal only between two passable cells: a plain reference."""
    free = passable.copy()
    free[start[1], start[0]] = True
    height, width = free.shape
    distance = np.full(free.shape, UNREACHED, dtype=np.int32)
    distance[start[1], start[0]] = 0
    queue = deque([start])
    while queue:
        x, y = queue.popleft()
        for dx, dy in (*ORTHOGONAL, *DIAGONAL):
            nx, ny = x + dx, y + dy
            if not (0 <= nx < width and 0 <= ny < height) or not free[ny, nx] or distance[ny, nx] != UNREACHED:
                continue
            if dx and dy and not (free[y, nx] and free[ny, x]):
                continue
            distance[ny, nx] = distance[y, x] + 1
            queue.append((nx, ny))
    return distance


def test_terrain_distances_are_breadth_first_steps():
    rng = np.random.default_rng(6)
    for _ in range(150):
        shape = tuple(int(v) for v in rng.integers(1, 30, size=2))
        passable = rng.random(shape) < rng.uniform(0.3, 0.95)
        start = (int(rng.integers(shape[1])), int(rng.integers(shape[0])))
        assert np.array_equal(distances_from(passable, start), _flood(passable, start))
