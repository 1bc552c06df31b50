"""WIDE_AREA_EXPLORATION (thesis 4.2.5): choosing another local map, revenue sharing, blocked areas.

The environment is 504x504 cells: 16x16 local maps of 84 cells on a 28-cell grid.
Wide-area grids are written as ASCII, one row per j (top row j = 0), one column per i:

    '.'  mapped to the platform's explored threshold (0.5 in the shipped robot file), 5% occupied
    '?'  unexplored (nothing mapped)
    'X'  unexplored, and reported unreachable by some robot

The robot stands at the centre of local map (7, 7), written 'R' (mapped like '.').
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from agora.agents.aggregator.store import MapStore
from agora.robot_core.behaviours.base import Handlers, Outcome, RobotContext, StackEntry
from agora.robot_core.behaviours.local_area_exploration import LocalAreaExploration
from agora.robot_core.behaviours.wide_area_exploration import (
    FAILED_MEMORY_TICKS,
    SEARCH_RADIUS_MAPS,
    SESSION_KEY,
    STATS_KEY,
    WideAreaState,
    WideAreaExploration,
    estimate_area,
)
from agora.robot_core.cells import UNMAPPED, encode_cells
from agora.robot_core.exploration_stats import ExplorationStats, parse_exploration_stats
from agora.robot_core.geometry import Pose
from agora.robot_core.local_map import LocalMap, MapGeometry
from agora.robot_core.motion import default_robot_file, parse_robot_file
from agora.robot_core.planning.terrain import TERRAIN_CELLS
from agora.robot_core.rle import compress
from agora.schemas.common import PoseData
from agora.schemas.compute import Economy
from agora.schemas.mapping import BlockedReport, LocalMapSubmission, ScanRecord, WideAreaGrid

ROBOT_TOML = default_robot_file().read_text()
MOTION = parse_robot_file(ROBOT_TOML)
STATS = parse_exploration_stats(ROBOT_TOML)
GEOMETRY = MapGeometry()  # 504 cells, 16x16 local maps
N = GEOMETRY.maps_per_axis
HERE = (7, 7)
FREE = int(encode_cells(False, 0.0, error_scale=40.0))
WAE, LAE = "WIDE_AREA_EXPLORATION", "LOCAL_AREA_EXPLORATION"
ECONOMY = Economy()  # ks = 0.1
SHARING = Economy(ks=0.25)

# Around the robot: its own map and its neighbours mapped, except one unexplored
# neighbour to the east (8, 7), which is too close to be a wide-area target.
SURROUNDINGS = """
????????????????
????????????????
????????????????
????????????????
????????????????
????????????????
??????...???????
??????.R????????
??????...???????
????????????????
????????????????
????????????????
????????????????
????????????????
????????????????
????????????????
"""

# Everything near the robot explored but one local map, three steps north-east.
ONE_LEFT = """
................
................
................
................
..........?.....
................
................
.......R........
................
................
................
................
................
................
................
................
"""

# A room the robot has explored, and a corridor out of it (j = 11) leading to unexplored ground
# (15, 11), eight steps away: farther than the first search radius.
DOORWAY_FAR = """
XXXXXXXXXXXXXXXX
XXXXXXXXXXXXXXXX
XXXXXXXXXXXXXXXX
XXXXXXXXXXXXXXXX
XXXXX.....XXXXXX
XXXXX.....XXXXXX
XXXXX.....XXXXXX
XXXXX..R..XXXXXX
XXXXX.....XXXXXX
XXXXX.....XXXXXX
XXXXX.....XXXXXX
XXXXX..........?
XXXXXXXXXXXXXXXX
XXXXXXXXXXXXXXXX
XXXXXXXXXXXXXXXX
XXXXXXXXXXXXXXXX
"""


def wide_grid(text: str) -> WideAreaGrid:
    rows = [row.strip() for row in text.strip().splitlines()]
    chars = np.array([list(row) for row in rows])
    assert chars.shape == (N, N) and chars[HERE[1], HERE[0]] == "R"
    mapped = np.isin(chars, [".", "R"])
    return WideAreaGrid(mapped_fraction=np.where(mapped, STATS.explored_threshold, 0.0).astype(np.float32),
                        occupied_fraction=np.where(mapped, 0.05, 0.0).astype(np.float32),
                        blocked=chars == "X")


def map_centre_m(index: tuple[int, int]) -> tuple[float, float]:
    """Centre of local map (i, j) [m], from the grid layout: 28-cell steps, 84-cell maps of 0.02 m."""
    return ((index[0] * 28 + 42) * 0.02, (index[1] * 28 + 42) * 0.02)


def ctx_at(index: tuple[int, int] = HERE, *, wide: WideAreaGrid | None = None, economy: Economy = ECONOMY,
           grid: np.ndarray | None = None, memory: dict | None = None, handlers: Handlers | None = None,
           tick: int = 1) -> RobotContext:
    """The robot at the centre of local map ``index``."""
    grid = np.full((84, 84), UNMAPPED, dtype=np.uint8) if grid is None else grid
    x, y = map_centre_m(index)
    return RobotContext(rid="r1", tick=tick, pose=Pose(x, y, 0.0), cov_xy_m2=np.zeros((2, 2)), error_cells2=0.0,
                        battery=1.0, local_map=LocalMap.from_base(GEOMETRY, index, grid), motion=MOTION,
                        robot_toml=ROBOT_TOML, economy=economy, wide_area=wide,
                        memory={} if memory is None else memory,
                        handlers=Handlers() if handlers is None else handlers)


def choose(wide: WideAreaGrid | None, *, economy: Economy = ECONOMY):
    behaviour = WideAreaExploration()
    return behaviour.calculate_profit(behaviour.profit_request(ctx_at(wide=wide, economy=economy)))


def steps(a: tuple[int, int], b: tuple[int, int]) -> int:
    return max(abs(a[0] - b[0]), abs(a[1] - b[1]))


def with_blocked(wide: WideAreaGrid, index: tuple[int, int]) -> WideAreaGrid:
    blocked = wide.blocked.copy()
    blocked[index[1], index[0]] = True
    return dataclasses.replace(wide, blocked=blocked)


# ---------------------------------------------------------------- choosing a target


def test_an_unexplored_map_two_steps_away_is_chosen_and_navigated_to_by_follow_path():
    reply = choose(wide_grid(SURROUNDINGS))
    assert reply.utility > 0 and reply.target is not None
    assert steps(reply.target, HERE) >= 2, "nearer maps are local-area exploration's job"
    assert wide_grid(SURROUNDINGS).mapped_fraction[reply.target[1], reply.target[0]] == 0.0
    assert reply.extra["area_revenue"] > 0
    assert reply.profit.gross_profit == pytest.approx(Economy().ks * reply.extra["area_revenue"])
    assert reply.navigation.navigation_type == "follow_path"
    assert reply.navigation.target_point == pytest.approx(map_centre_m(reply.target))


def test_the_wide_area_share_ks_scales_the_gross_profit():
    low, high = choose(wide_grid(SURROUNDINGS), economy=Economy(ks=0.1)), \
        choose(wide_grid(SURROUNDINGS), economy=Economy(ks=0.4))
    assert high.target == low.target
    assert high.profit.gross_profit == pytest.approx(4 * low.profit.gross_profit)
    assert high.utility > low.utility


def test_blocked_areas_are_never_chosen():
    """Block each choice in turn: every reachable candidate comes up once, then nothing is left."""
    wide = wide_grid(SURROUNDINGS)
    chosen = []
    for _ in range(30):
        reply = choose(wide)
        if reply.utility == 0.0:
            break
        assert not wide.blocked[reply.target[1], reply.target[0]]
        chosen.append(reply.target)
        wide = with_blocked(wide, reply.target)
    assert len(set(chosen)) == len(chosen)
    # Every map two steps out that a mapped neighbour leads to. The corners of that ring, and (9, 7)
    # behind the unexplored (8, 7), are not: a diagonal step needs both maps beside it mapped.
    assert set(chosen) == {(6, 5), (7, 5), (8, 5), (5, 6), (5, 7), (5, 8), (6, 9), (7, 9), (8, 9), (9, 6), (9, 8)}


def test_the_blocked_bit_in_the_aggregators_grid_excludes_the_target():
    blocked = SURROUNDINGS.strip().splitlines()
    # Block the whole two-step ring except (8, 9), to the south.
    rows = [list(row) for row in blocked]
    for i in range(5, 10):
        for j in range(5, 10):
            if steps((i, j), HERE) == 2 and (i, j) != (8, 9):
                rows[j][i] = "X"
    reply = choose(wide_grid("\n".join("".join(r) for r in rows)))
    assert reply.target == (8, 9)


def test_explored_maps_are_never_chosen():
    reply = choose(wide_grid(ONE_LEFT))
    assert reply.target == (10, 4) and reply.utility > 0
    everything_explored = ONE_LEFT.replace("?", ".")
    assert choose(wide_grid(everything_explored)).utility == 0.0


def test_a_map_just_below_the_explored_threshold_is_still_a_target():
    wide = wide_grid(ONE_LEFT.replace("?", "."))
    mapped = wide.mapped_fraction.copy()
    mapped[4, 10] = STATS.explored_threshold - 0.1
    reply = choose(dataclasses.replace(wide, mapped_fraction=mapped))
    assert reply.target == (10, 4)
    # Less is left to map there than in an unexplored map.
    assert reply.extra["area_revenue"] < choose(wide_grid(ONE_LEFT)).extra["area_revenue"]


def known_ground(text: str) -> np.ndarray:
    """Terrain cells known free: the central block of every local map drawn '.' or 'R'."""
    rows = [row.strip() for row in text.strip().splitlines()]
    per_block = GEOMETRY.step_cells // TERRAIN_CELLS
    known = np.zeros((GEOMETRY.env_cells // TERRAIN_CELLS,) * 2, dtype=bool)
    for j, row in enumerate(rows):
        for i, ch in enumerate(row):
            if ch in ".R":
                known[(j + 1) * per_block:(j + 2) * per_block, (i + 1) * per_block:(i + 2) * per_block] = True
    return known


def with_ground(text: str) -> WideAreaGrid:
    return dataclasses.replace(wide_grid(text), terrain=known_ground(text))


def test_over_terrain_with_nothing_left_nearby_the_search_widens_to_ground_beyond_the_room():
    reply = choose(with_ground(DOORWAY_FAR))
    assert reply.target == (15, 11) and reply.utility > 0
    assert steps(reply.target, HERE) > SEARCH_RADIUS_MAPS
    assert reply.extra["planned_moves"] > choose(wide_grid(ONE_LEFT)).extra["planned_moves"]
    assert reply.navigation.waypoints_m, "the way out of the room"


def test_over_local_maps_the_search_does_not_widen():
    assert choose(wide_grid(DOORWAY_FAR)).utility == 0.0


def test_the_search_widens_only_when_nearer_maps_offer_nothing():
    """A map within the first radius wins, even if a farther one promises more (the search stops there)."""
    rows = [list(row) for row in DOORWAY_FAR.strip().splitlines()]
    rows[4][9] = "?"  # partly mapped below, so it promises less than the unexplored map beyond the doorway
    text = "\n".join("".join(row) for row in rows)
    wide = with_ground(text)
    mapped = wide.mapped_fraction.copy()
    mapped[4, 9] = STATS.explored_threshold - 0.05
    reply = choose(dataclasses.replace(wide, mapped_fraction=mapped))
    assert reply.target == (9, 4)


def test_ground_out_of_reach_of_the_error_budget_is_not_a_target_however_wide_the_search():
    reply = choose(with_ground(DOORWAY_FAR), economy=Economy(emax=2.0))
    assert reply.utility == 0.0 and reply.target is None


def test_without_a_wide_area_grid_nothing_is_worth_doing():
    reply = choose(None)
    assert reply.utility == 0.0 and reply.target is None


# ---------------------------------------------------------------- routes over known terrain

# The robot's room: everything west of a wall at x = 5.32 m (terrain column 38) is known free ground; beyond the
# wall the unexplored local map (10, 7) is known free too, along a strip. DOOR_ROWS open the wall.
WALL_COLUMN = 38
DOOR_ROWS = slice(60, 63)
FAR_STRIP = slice(20, 66)


def terrain(*, door: bool) -> np.ndarray:
    n = GEOMETRY.env_cells // TERRAIN_CELLS
    known = np.zeros((n, n), dtype=bool)
    known[:, :WALL_COLUMN] = True
    known[FAR_STRIP, WALL_COLUMN + 1:] = True
    if door:
        known[DOOR_ROWS, WALL_COLUMN] = True
    return known


def choose_over(known: np.ndarray | None, unseen: np.ndarray | None = None):
    wide = dataclasses.replace(wide_grid(ONE_LEFT.replace("?", ".")), terrain=known, unseen=unseen)
    mapped = wide.mapped_fraction.copy()
    mapped[7, 10] = 0.0
    return choose(dataclasses.replace(wide, mapped_fraction=mapped))


def test_over_local_maps_the_route_goes_through_the_wall_over_terrain_round_by_the_door():
    straight = choose_over(None)
    assert straight.target == (10, 7) and straight.navigation.waypoints_m == []
    round_by = choose_over(terrain(door=True))
    assert round_by.target == (10, 7) and round_by.utility > 0
    assert round_by.navigation.target_point == pytest.approx(map_centre_m((10, 7)), abs=0.1)
    way = round_by.navigation.waypoints_m
    side = TERRAIN_CELLS * GEOMETRY.cell_m
    assert any(abs(x - (WALL_COLUMN + 0.5) * side) < 2 * side and y > DOOR_ROWS.start * side - 2 * side
               for x, y in way), f"the way passes the door: {way}"
    assert way[-1] == pytest.approx(round_by.navigation.target_point)
    assert round_by.extra["planned_moves"] > 2 * straight.extra["planned_moves"]
    assert round_by.utility < straight.utility


def test_over_terrain_a_map_behind_a_wall_without_a_door_is_not_a_target():
    assert choose_over(terrain(door=False)).utility == 0.0


def test_over_terrain_the_goal_is_the_edge_of_known_ground_nearest_the_maps_centre():
    known = terrain(door=True)
    known[:, 45:] = False  # the map's centre (terrain column 46) not known yet
    reply = choose_over(known)
    side = TERRAIN_CELLS * GEOMETRY.cell_m
    assert reply.target == (10, 7)
    assert reply.navigation.target_point == pytest.approx((44.5 * side, map_centre_m((10, 7))[1]), abs=side)


def test_over_terrain_a_trip_to_the_edge_of_known_ground_costs_the_way_on_to_the_areas_centre_too():
    """A goal at the near edge of the area is only a few moves into it: priced at that, every area beside known
    ground would be a trip of a few moves for a whole area's revenue, and robots would hop from area to area."""
    whole = choose_over(terrain(door=True))
    known = terrain(door=True)
    known[:, 41:] = False  # known ground ends 1 terrain cell into the area, 6 short of its centre
    edge = choose_over(known)
    side = TERRAIN_CELLS * GEOMETRY.cell_m
    assert edge.target == (10, 7) and edge.navigation.target_point[0] == pytest.approx(40.5 * side)
    assert edge.extra["planned_moves"] >= whole.extra["planned_moves"] - 1


def test_over_terrain_with_unseen_ground_the_goal_is_the_ground_next_to_it_and_without_any_there_is_none():
    known = terrain(door=True)
    known[:, 45:] = False
    side = TERRAIN_CELLS * GEOMETRY.cell_m
    unseen = np.zeros_like(known)
    unseen[FAR_STRIP, 45:] = True  # unseen ground right beyond the known edge
    reply = choose_over(known, unseen)
    assert reply.target == (10, 7) and reply.utility > 0
    assert reply.navigation.target_point == pytest.approx((44.5 * side, map_centre_m((10, 7))[1]), abs=side)
    # Unseen ground only beyond two closed columns (a wall): the map has nothing the robot can drive up to.
    walled = np.zeros_like(known)
    walled[FAR_STRIP, 47:] = True
    assert choose_over(known, walled).utility == 0.0
    assert choose_over(known, np.zeros_like(known)).utility == 0.0, "nothing unseen"


# ---------------------------------------------------------------- fig. 4.16 estimate


def _estimate(mapped_fraction: float, cov: np.ndarray) -> float:
    request = ctx_at(wide=wide_grid(SURROUNDINGS)).profit_request(WAE)
    return estimate_area(mapped_fraction=mapped_fraction, cov=cov, heading_rad=0.0, request=request).revenue


def test_a_more_mapped_area_is_expected_to_earn_less():
    zero = np.zeros((2, 2))
    assert _estimate(0.0, zero) > _estimate(0.2, zero) > _estimate(0.4, zero) > 0
    assert _estimate(STATS.explored_threshold, zero) == 0.0


def test_a_larger_error_on_arrival_is_expected_to_earn_less():
    # error magnitude sqrt(det C) / cell^2: 4e-4 m^2 on each axis is 1 cell^2, 4e-3 is 10 cells^2.
    revenues = [_estimate(0.0, s * np.eye(2)) for s in (0.0, 4e-4, 4e-3)]
    assert revenues[0] > revenues[1] > revenues[2] > 0


# ---------------------------------------------------------------- execution


def test_it_requires_follow_path_until_it_arrives_in_the_target_map():
    behaviour = WideAreaExploration()
    ctx = ctx_at(wide=wide_grid(SURROUNDINGS))
    reply = behaviour.calculate_profit(behaviour.profit_request(ctx))
    entry = behaviour.adopt(ctx, reply)
    check = behaviour.check_state(ctx, entry)
    assert check.outcome is Outcome.REQUIRE and check.require == "FOLLOW_PATH"
    assert check.navigation.target_point == pytest.approx(map_centre_m(reply.target))
    arrived = ctx_at(reply.target, wide=wide_grid(SURROUNDINGS), memory=ctx.memory)
    assert behaviour.check_state(arrived, entry).outcome is Outcome.SUCCESS


def _session(target: tuple[int, int] = (9, 7), *, economy: Economy = SHARING) -> RobotContext:
    """The robot arrived in ``target`` and WIDE_AREA_EXPLORATION succeeded there."""
    ctx = ctx_at(target, economy=economy)
    WideAreaExploration().handle_success(ctx, StackEntry(name=WAE, adopted_tick=0, target=target))
    return ctx


def test_revenue_of_maps_overlapping_the_session_area_is_shared_by_their_overlap():
    ctx = _session((9, 7))
    assert ctx.memory[SESSION_KEY].index == (9, 7)
    elsewhere = {LAE: 100.0}
    ctx.handlers.emit("profit_allocated", elsewhere, (5, 5))
    assert elsewhere == {LAE: 100.0}
    here = {LAE: 100.0}
    ctx.handlers.emit("profit_allocated", here, (9, 7))
    assert here[WAE] == pytest.approx(25.0) and here[LAE] == pytest.approx(75.0)
    # The robot's local map re-centred one step east: two thirds of that map lie in the area.
    beside = {LAE: 90.0}
    ctx.handlers.emit("profit_allocated", beside, (10, 7))
    assert beside[WAE] == pytest.approx(0.25 * 90.0 * 2 / 3) and sum(beside.values()) == pytest.approx(90.0)
    assert ctx.handlers.count("profit_allocated") == 1, "the session is still open: its handler stays"


def known_disc(radius_cells: int = 24) -> np.ndarray:
    """A local map mapped free around its centre, unmapped elsewhere."""
    grid = np.full((84, 84), UNMAPPED, dtype=np.uint8)
    yy, xx = np.mgrid[0:84, 0:84]
    grid[(xx - 42) ** 2 + (yy - 42) ** 2 <= radius_cells ** 2] = FREE
    return grid


def unmapped_third(side: str) -> np.ndarray:
    """A local map mapped free but for its middle-row block in the western or eastern third."""
    grid = np.full((84, 84), FREE, dtype=np.uint8)
    columns = slice(0, 28) if side == "west" else slice(56, 84)
    grid[28:56, columns] = UNMAPPED
    return grid


@pytest.mark.parametrize("side, owed", [("west", 0.25), ("east", 0.0)])
def test_a_target_in_the_session_area_owes_ks_after_the_local_map_moved_on_and_one_outside_owes_nothing(
        side: str, owed: float):
    ctx = _session((9, 7))
    # The robot explored on east: its local map is now (10, 7), whose western two thirds lie in (9, 7).
    ctx.handlers.emit("local_map_changed", (9, 7), (10, 7))
    x, y = map_centre_m((10, 7))
    ctx.pose, ctx.local_map = Pose(x, y, 0.0), LocalMap.from_base(GEOMETRY, (10, 7), unmapped_third(side))
    lae = LocalAreaExploration()
    reply = lae.calculate_profit(lae.profit_request(ctx))
    assert reply.utility > 0
    target_x_m = reply.navigation.target_point[0]
    area_east_edge_m = (9 * 28 + 84) * 0.02
    assert (target_x_m < area_east_edge_m) == (side == "west")
    assert reply.profit.profit_to_attribute == pytest.approx(owed * reply.profit.gross_profit)


def test_the_session_ends_once_the_local_map_leaves_the_area_and_the_map_it_left_is_still_paid_for():
    ctx = _session((9, 7))
    ctx.local_map = LocalMap.from_base(GEOMETRY, (9, 7), known_disc())
    lae = LocalAreaExploration()
    request = lae.profit_request(ctx)
    assert request.revenue_share == 0.25
    reply = lae.calculate_profit(request)
    assert reply.utility > 0
    assert reply.profit.profit_to_attribute == pytest.approx(0.25 * reply.profit.gross_profit)

    ctx.handlers.emit("local_map_changed", (9, 7), (10, 7))
    ctx.handlers.emit("local_map_changed", (10, 7), (11, 7))  # a third of (11, 7) is still in the area
    assert ctx.memory[SESSION_KEY].open
    ctx.handlers.emit("local_map_changed", (11, 7), (12, 7))  # no overlap: the robot has left
    assert not ctx.memory[SESSION_KEY].open and ctx.handlers.count("local_map_changed") == 0
    # Back in the same area later: the session is over, its targets owe nothing.
    assert lae.profit_request(ctx).revenue_share == 0.0
    # The map it left from is still paid for (its submission's receipt comes after the change), then no more.
    allocation = {LAE: 90.0}
    ctx.handlers.emit("profit_allocated", allocation, (11, 7))
    assert allocation[WAE] == pytest.approx(0.25 * 90.0 / 3)
    assert ctx.handlers.count("profit_allocated") == 0
    later = {LAE: 100.0}
    ctx.handlers.emit("profit_allocated", later, (9, 7))
    assert later == {LAE: 100.0}


def test_a_newer_session_replaces_the_older_one():
    ctx = _session((9, 7))
    WideAreaExploration().handle_success(ctx, StackEntry(name=WAE, adopted_tick=5, target=(3, 3)))
    assert ctx.memory[SESSION_KEY].index == (3, 3)
    old_area = {LAE: 100.0}
    ctx.handlers.emit("profit_allocated", old_area, (9, 7))
    assert old_area == {LAE: 100.0}, "the replaced session is owed nothing more"
    new_area = {LAE: 100.0}
    ctx.handlers.emit("profit_allocated", new_area, (3, 3))
    assert new_area[WAE] == pytest.approx(25.0)
    assert ctx.handlers.count("profit_allocated") == 1


def test_a_trip_stopping_short_of_the_area_fails_and_is_not_retried_soon_one_inside_the_area_succeeds():
    behaviour = WideAreaExploration()
    handlers, memory, economy = Handlers(), {}, SHARING

    def robot(index: tuple[int, int], moves: int, tick: int) -> RobotContext:
        ctx = ctx_at(index, economy=economy, memory=memory, handlers=handlers, tick=tick,
                     wide=wide_grid(SURROUNDINGS))
        ctx.moves = moves
        return ctx

    def adopt(ctx: RobotContext) -> StackEntry:
        entry = behaviour.adopt(ctx, None)
        entry.target, entry.state_as(WideAreaState).planned_moves = (10, 7), 9
        assert behaviour.check_state(ctx, entry).outcome is Outcome.REQUIRE  # FOLLOW_PATH pushed
        return entry

    # FOLLOW_PATH takes the robot into (8, 7), then ends at the edge of known terrain, short of (10, 7)'s area.
    entry, edge = adopt(robot((7, 7), 0, 1)), robot((8, 7), 4, 5)
    assert behaviour.check_state(edge, entry).outcome is Outcome.REQUIRE
    check = behaviour.check_state(edge, entry)
    assert check.outcome is Outcome.FAILURE and "short of the target area" in check.message
    behaviour.handle_failure(edge, entry)
    assert edge.outbox == [], "the robot moved towards it: not proven unreachable, nothing reported"
    assert SESSION_KEY not in memory and memory.get(STATS_KEY, []) == []
    assert behaviour.profit_request(robot((8, 7), 4, 6)).wide_blocked[7, 10], "not offered again for a while"
    # Later the robot goes for (10, 7) again and gets inside its area, one map short of its centre block.
    entry, inside = adopt(robot((7, 7), 10, 300)), robot((9, 7), 16, 306)
    check = behaviour.check_state(inside, entry)
    assert check.outcome is Outcome.SUCCESS and "inside the area" in check.message
    behaviour.handle_success(inside, entry)
    assert memory[SESSION_KEY].index == (10, 7) and memory[STATS_KEY] == [(10, 7)]


def test_an_area_reached_is_not_offered_again_for_a_while():
    behaviour = WideAreaExploration()
    wide = wide_grid(SURROUNDINGS)
    ctx = ctx_at(wide=wide, tick=10)
    first = behaviour.calculate_profit(behaviour.profit_request(ctx))
    arrived = ctx_at(first.target, memory=ctx.memory, handlers=ctx.handlers, tick=20)
    behaviour.handle_success(arrived, StackEntry(name=WAE, adopted_tick=10, target=first.target))
    # Back where it started soon after, the robot is sent somewhere else, not back to the area it left.
    soon = behaviour.calculate_profit(behaviour.profit_request(ctx_at(wide=wide, memory=ctx.memory, tick=30)))
    assert soon.utility > 0 and soon.target != first.target
    later = ctx_at(wide=wide, memory=ctx.memory, tick=21 + FAILED_MEMORY_TICKS)
    assert behaviour.calculate_profit(behaviour.profit_request(later)).target == first.target


def test_an_unreachable_target_is_reported_and_then_treated_as_blocked():
    behaviour = WideAreaExploration()
    wide = wide_grid(SURROUNDINGS)
    ctx = ctx_at(wide=wide, tick=10)
    entry = StackEntry(name=WAE, adopted_tick=5, target=(7, 5), state=WideAreaState(unreachable=True))
    behaviour.handle_failure(ctx, entry)
    assert ctx.outbox == [("map/blocked", BlockedReport(rid="r1", index=(7, 5)))]
    request = behaviour.profit_request(ctx)
    assert request.wide_blocked[5, 7] and not request.wide_blocked[7, 5]  # [j, i]
    assert not wide.blocked[5, 7], "the aggregator's grid itself is left alone"
    assert behaviour.calculate_profit(request).target != (7, 5)
    # Long after, the robot tries it again.
    ctx.tick += 1000
    assert not behaviour.profit_request(ctx).wide_blocked[5, 7]


def test_a_target_explored_by_another_robot_is_not_reported_unreachable():
    behaviour = WideAreaExploration()
    ctx = ctx_at(wide=wide_grid(SURROUNDINGS))
    behaviour.handle_failure(ctx, StackEntry(name=WAE, adopted_tick=0, target=(7, 5)))
    assert ctx.outbox == []


# ---------------------------------------------------------------- exploration statistics


def test_a_robot_file_without_statistics_is_refused_by_name():
    with pytest.raises(ValueError, match=r"\[exploration_statistics\]"):
        parse_exploration_stats("[body]\nradius_m = 0.06\n")


def test_per_target_interpolates_between_bins_and_clamps_at_the_ends():
    stats = ExplorationStats(mapped_fraction_bins=(0.2, 0.6), cells_per_target=(100.0, 20.0),
                             moves_per_target=(2.0, 4.0), explored_threshold=0.5)
    assert stats.per_target(0.4) == pytest.approx((60.0, 3.0))
    assert stats.per_target(0.3) == pytest.approx((80.0, 2.5))
    assert stats.per_target(0.0) == pytest.approx((100.0, 2.0))
    assert stats.per_target(0.6) == pytest.approx((20.0, 4.0))
    assert stats.per_target(0.95) == pytest.approx((20.0, 4.0))


# ---------------------------------------------------------------- the aggregator's wide-area grid


def test_the_wide_area_grid_counts_a_submitted_map_and_its_overlap_with_neighbours():
    store = MapStore(geometry=GEOMETRY, economy=Economy())
    cells = np.full((84, 84), UNMAPPED, dtype=np.uint8)
    cells[:, :42] = FREE  # the western half of local map (7, 7)
    scan = ScanRecord(scan_id=1, pose=PoseData(x_m=4.76, y_m=4.76, theta_rad=0.0), error_cells2=0.0)
    receipt = store.submit(LocalMapSubmission(rid="r1", seq=0, index=(7, 7), cells_rle=compress(cells),
                                              scans=[scan]))
    assert receipt.status == "accepted"
    mapped, occupied = store.wide_area()
    assert mapped[7, 7] == pytest.approx(0.5)
    assert mapped[7, 6] == pytest.approx(0.5)  # (6, 7) overlaps columns 0..55 of (7, 7): the whole half
    assert mapped[7, 8] == pytest.approx(14 / 84)  # (8, 7) overlaps columns 28..83: 14 of them free
    assert mapped[8, 7] == pytest.approx(2 / 3 * 0.5)  # (7, 8) overlaps rows 28..83
    assert mapped[7, 10] == 0.0 and mapped[0, 0] == 0.0
    assert occupied.max() == 0.0
