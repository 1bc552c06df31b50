"""Same answers (issue 28, point 7): the sped-up evaluation path answers recorded requests bit for bit
as the code before it did (kept in agora.robot_core._reference).

The requests were recorded from fixed-seed missions by bench/capture_fixture.py (routes over local maps
and over terrain); re-run it to refresh the fixture after a change to the ProfitRequest schema.
"""

from __future__ import annotations

import dataclasses
import zlib
from pathlib import Path

import msgpack
import numpy as np
import pytest

from agora.robot_core._reference import astar as old_astar
from agora.robot_core._reference import clearance as old_clearance
from agora.robot_core._reference import route as old_route
from agora.robot_core._reference.profit import local_area_profit, wide_area_profit
from agora.robot_core.behaviours.local_area_exploration import LocalAreaExploration
from agora.robot_core.behaviours.wide_area_exploration import WideAreaExploration
from agora.robot_core.local_map import LocalMap, MapGeometry
from agora.robot_core.planning import astar, route
from agora.robot_core.planning.clearance import ClearanceMap, move_is_clear
from agora.schemas.codec import decode, encode
from agora.schemas.compute import ProfitRequest

FIXTURE = Path(__file__).parent / "data" / "profit_requests.msgpack.zlib"


def _requests(behaviour: str) -> list[ProfitRequest]:
    blobs = msgpack.unpackb(zlib.decompress(FIXTURE.read_bytes()), raw=False)
    requests = [decode(blob, ProfitRequest) for blob in blobs]
    return [r for r in requests if r.behaviour == behaviour]


LOCAL = _requests("LOCAL_AREA_EXPLORATION")
WIDE = _requests("WIDE_AREA_EXPLORATION")


def test_the_fixture_holds_requests_that_choose_targets():
    # Requests where nothing wins would compare trivially: most of them pick a target.
    assert len(LOCAL) >= 40 and len(WIDE) >= 40
    assert sum(local_area_profit(r).target is not None for r in LOCAL) >= len(LOCAL) // 2
    assert sum(wide_area_profit(r).target is not None for r in WIDE) >= len(WIDE) // 4
    assert any(r.wide_terrain is not None for r in WIDE) and any(r.wide_terrain is None for r in WIDE)


@pytest.mark.parametrize("n", range(len(LOCAL)))
def test_local_area_replies_are_bit_identical(n):
    request = LOCAL[n]
    assert encode(LocalAreaExploration().calculate_profit(request)) == encode(local_area_profit(request))


@pytest.mark.parametrize("n", range(len(WIDE)))
def test_wide_area_replies_are_bit_identical(n):
    request = WIDE[n]
    assert encode(WideAreaExploration().calculate_profit(request)) == encode(wide_area_profit(request))


def _local_map(request: ProfitRequest) -> LocalMap:
    return LocalMap.from_base(MapGeometry(*request.geometry), tuple(request.local_index), request.local_cells)


def test_move_clearance_matches_the_old_check_on_recorded_maps():
    rng = np.random.default_rng(28)
    disagreements = checked = 0
    for request in LOCAL[::3]:
        local = _local_map(request)
        geometry = local.geometry
        ix0, iy0 = geometry.origin_cells(local.index)
        side_m = geometry.local_cells * geometry.cell_m
        clearance = ClearanceMap(local, radius_m=0.07)
        for _ in range(300):
            start = (ix0 * geometry.cell_m + rng.uniform(-0.1, side_m + 0.1),
                     iy0 * geometry.cell_m + rng.uniform(-0.1, side_m + 0.1))
            angle, length = rng.uniform(-np.pi, np.pi), rng.uniform(0.0, 0.3)
            end = (start[0] + length * np.cos(angle), start[1] + length * np.sin(angle))
            old = old_clearance.move_is_clear(local, start, end, radius_m=0.07)
            checked += 1
            disagreements += old != clearance.is_clear(start, end)
            disagreements += old != move_is_clear(local, start, end, radius_m=0.07)
            disagreements += (old_clearance.passes_near_obstacle(local, start, end, radius_m=0.07)
                              != clearance.passes_near_obstacle(start, end))
    assert checked > 1000 and disagreements == 0


def test_astar_and_local_plans_match_the_old_ones_on_recorded_maps():
    rng = np.random.default_rng(7)
    for request in LOCAL[::4]:
        local = _local_map(request)
        geometry = local.geometry
        ix0, iy0 = geometry.origin_cells(local.index)
        passable = route.passable_cells(local, radius_m=0.07)
        assert np.array_equal(passable, old_route.passable_cells(local, radius_m=0.07))
        free = np.argwhere(passable)
        for _ in range(3):
            (sy, sx), (gy, gx) = free[rng.integers(len(free), size=2)] if len(free) else ((0, 0), (0, 0))
            assert astar.astar(passable, (sx, sy), (gx, gy)) == old_astar.astar(passable, (sx, sy), (gx, gy))
            start_m = ((ix0 + sx + 0.5) * geometry.cell_m, (iy0 + sy + 0.5) * geometry.cell_m)
            toward_m = tuple(rng.uniform(-1.0, 1.0, size=2) + start_m)
            new_plan = route.plan_local(local, start_m, toward_m, radius_m=0.07)
            old_plan = old_route.plan_local(local, start_m, toward_m, radius_m=0.07)
            assert dataclasses.astuple(new_plan) == dataclasses.astuple(old_plan)


def test_coarse_route_steps_match_one_astar_per_goal():
    rng = np.random.default_rng(5)
    for _ in range(60):
        shape = tuple(rng.integers(3, 17, size=2))
        traversable = rng.random(shape) < rng.uniform(0.3, 0.9)
        start = (int(rng.integers(shape[1])), int(rng.integers(shape[0])))
        steps = route.coarse_route_steps(traversable, start)
        for j in range(shape[0]):
            for i in range(shape[1]):
                passable = traversable.copy()
                passable[j, i] = True
                path = old_astar.astar(passable, start, (i, j), diagonal=True)
                assert steps[j, i] == (-1 if path is None else len(path) - 1), (traversable, start, (i, j))
