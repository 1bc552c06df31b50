"""COLLABORATION mode's pure parts (5.2.2, 5.2.3): SUPERVISION's estimate (fig. 5.6), CLOSE_LOOP's
value, RECONNAISSANCE's search, and fig. 5.5's proposals and bids."""

from __future__ import annotations

import dataclasses
import math
from itertools import pairwise

import numpy as np
import pytest

from agora.agents.robot.coalition_member import LEFT_AREA_TICKS, CoalitionMember
from agora.robot_core.behaviours import default_registry
from agora.robot_core.behaviours.base import LEAVE_KEY, Outcome, RobotContext
from agora.robot_core.behaviours.close_loop import MAX_FAILURES as CLOSE_LOOP_MAX_FAILURES
from agora.robot_core.behaviours.close_loop import CloseLoop, CloseLoopState, sight_line, viewing_spot
from agora.robot_core.loop_closing import VIEWS_PER_CLOSE, closable_at_emax, worth_closing
from agora.robot_core.behaviours.reconnaissance import ReconnaissanceState, rotations_per_turn, search_points
from agora.robot_core.behaviours.supervision import Supervision
from agora.robot_core.cells import encode_cells
from agora.robot_core.collaboration import bids_for, evaluate_collaboration, join_estimate, proposal_for
from agora.robot_core.control import BehaviourControl
from agora.robot_core.geometry import Pose
from agora.robot_core.local_map import LocalMap, MapGeometry
from agora.robot_core.motion import default_robot_file, parse_robot_file
from agora.robot_core.planning.terrain import TERRAIN_CELLS
from agora.schemas.coalition import Coalition, CoalitionRegion, OpenProposals, Proposal, crowds
from agora.schemas.common import PoseData
from agora.schemas.compute import Economy, NavigationData, ProfitReply, ProfitRequest
from agora.schemas.robot import RobotSighting, RobotState

ROBOT_TOML = default_robot_file().read_text()
MOTION = parse_robot_file(ROBOT_TOML)
GEOMETRY = MapGeometry()  # 504 cells, 16 x 16 local maps
ECONOMY = Economy(emax=20.0)
N = GEOMETRY.maps_per_axis
CM = 0.01


def request(behaviour: str, *, x_m: float = 5.0, y_m: float = 5.0, sigma_m: float = 0.0, **fields) -> ProfitRequest:
    """A robot at (x, y) in a fresh environment (nothing mapped) with an isotropic error sigma."""
    wide = dict(wide_mapped=np.zeros((N, N), np.float32), wide_occupied=np.zeros((N, N), np.float32),
                wide_blocked=np.zeros((N, N), bool))
    return ProfitRequest(behaviour=behaviour, rid="r1", pose=PoseData(x_m, y_m, 0.0),
                         cov_xy_m2=np.eye(2) * sigma_m ** 2, battery=1.0,
                         local_index=GEOMETRY.index_for(x_m, y_m),
                         local_cells=np.full((84, 84), 127, np.uint8), robot_toml=ROBOT_TOML, economy=ECONOMY,
                         **{**wide, **fields})


def trail(n: int, *, step_m: float = 0.02, sigma_growth_m: float = 0.004) -> dict:
    """A straight trail of n scans whose error grows along it, 50 new cells each."""
    poses = np.array([[4.0 + step_m * i, 5.0, 0.0] for i in range(n)])
    covs = np.array([np.eye(2) * (sigma_growth_m * i) ** 2 for i in range(n)])
    return dict(trail_poses=poses, trail_covs=covs, trail_cells=np.full(n, 50, np.int32))


def explorer_request(n: int, **kw) -> ProfitRequest:
    return request("CLOSE_LOOP", x_m=4.0 + 0.02 * n, sigma_m=0.004 * n, supervisor="r2",
                   supervisor_pose=PoseData(4.8, 5.4, 0.0), supervisor_cov_xy_m2=np.eye(2) * 1e-4,
                   supervisor_ready=True, **{"loop_share": 0.5, **trail(n), **kw})


# ------------------------------------------------------------ CLOSE_LOOP (5.2.3)

def test_closing_a_loop_is_worth_more_the_more_error_the_path_carries():
    short = CloseLoop().calculate_profit(explorer_request(60))
    long = CloseLoop().calculate_profit(explorer_request(160))
    assert 0.0 < short.extra["adjustment_gain"] < long.extra["adjustment_gain"]
    assert long.utility > 0.0
    assert long.navigation.target_point == (4.8, 5.4)  # the view is put on the supervisor


def test_no_loop_to_close_without_a_supervisor_standing_ready_or_without_a_path():
    assert CloseLoop().calculate_profit(dataclasses.replace(explorer_request(160), supervisor_ready=False)).utility == 0
    assert CloseLoop().calculate_profit(dataclasses.replace(explorer_request(160), supervisor="")).utility == 0
    assert CloseLoop().calculate_profit(explorer_request(10)).utility == 0  # explore first


def test_no_trip_back_to_a_supervisor_too_inaccurate_to_halve_the_explorers_error():
    # A supervisor nearly as uncertain as the explorer: the close would be refused on arrival
    # (``worth_closing``), so driving back is worth nothing now.
    worth = explorer_request(160)
    vague = dataclasses.replace(worth, supervisor_cov_xy_m2=np.asarray(worth.cov_xy_m2) * 0.8)
    assert CloseLoop().calculate_profit(worth).utility > 0.0
    assert CloseLoop().calculate_profit(vague).utility == 0.0


def test_the_share_owed_to_the_supervisor_lowers_the_explorers_utility():
    mine = CloseLoop().calculate_profit(explorer_request(160, loop_share=0.1)).utility
    shared = CloseLoop().calculate_profit(explorer_request(160, loop_share=0.9)).utility
    assert mine > shared > 0.0


def test_a_viewing_spot_is_known_free_ground_within_camera_range_of_the_supervisor():
    free = int(encode_cells(False, 0.0, error_scale=20.0))
    local = LocalMap.from_base(GEOMETRY, (6, 6), np.full((84, 84), free, np.uint8))
    ox, oy = GEOMETRY.origin_cells((6, 6))
    supervisor = ((ox + 42) * GEOMETRY.cell_m, (oy + 42) * GEOMETRY.cell_m)
    robot = (supervisor[0] + 0.6, supervisor[1])
    spot = viewing_spot(local, supervisor, robot, MOTION)
    assert spot is not None
    distance = math.hypot(spot[0] - supervisor[0], spot[1] - supervisor[1])
    assert MOTION.camera_near_m <= distance <= MOTION.camera_far_m
    assert spot[0] > supervisor[0]  # on the robot's side
    unknown = LocalMap.empty(GEOMETRY, (6, 6))
    assert viewing_spot(unknown, supervisor, robot, MOTION) is None


def _free_map_with_wall(*, wall_dx_m: float, half_length_m: float) -> tuple[LocalMap, tuple[float, float]]:
    """A free local map, the supervisor at its centre and a wall across x = supervisor + wall_dx_m."""
    free = int(encode_cells(False, 0.0, error_scale=20.0))
    wall = int(encode_cells(True, 0.0, error_scale=20.0))
    grid = np.full((84, 84), free, np.uint8)
    column = 42 + round(wall_dx_m / GEOMETRY.cell_m)
    half = round(half_length_m / GEOMETRY.cell_m)
    grid[42 - half:42 + half + 1, column:column + 3] = wall
    ox, oy = GEOMETRY.origin_cells((6, 6))
    return LocalMap.from_base(GEOMETRY, (6, 6), grid), ((ox + 42.5) * GEOMETRY.cell_m, (oy + 42.5) * GEOMETRY.cell_m)


def test_a_viewing_spot_sees_the_supervisor_past_no_wall():
    local, supervisor = _free_map_with_wall(wall_dx_m=0.12, half_length_m=0.5)
    robot = (supervisor[0] + 0.6, supervisor[1])
    assert not sight_line(local, robot, supervisor, MOTION)
    spot = viewing_spot(local, supervisor, robot, MOTION)
    assert spot is not None and sight_line(local, spot, supervisor, MOTION)
    distance = math.hypot(spot[0] - supervisor[0], spot[1] - supervisor[1])
    assert MOTION.camera_near_m <= distance <= MOTION.camera_far_m
    # Straight across the wall would be nearer; the spot is round its end or on the supervisor's side.
    assert spot[0] < supervisor[0] + 0.12 or abs(spot[1] - supervisor[1]) > 0.5


def _explorer_near(pose: Pose, local: LocalMap, supervisor: tuple[float, float]) -> RobotContext:
    ctx = _explorer_seeing(1, [])
    state = dataclasses.replace(ctx.supervisor_state, pose=PoseData(*supervisor, 0.0))
    return dataclasses.replace(ctx, pose=pose, local_map=local, supervisor_state=state)


def test_an_explorer_near_its_supervisor_behind_a_wall_drives_to_a_spot_in_sight():
    local, supervisor = _free_map_with_wall(wall_dx_m=0.12, half_length_m=0.5)
    ctx = _explorer_near(Pose(supervisor[0] + 0.3, supervisor[1], math.pi), local, supervisor)
    behaviour = CloseLoop()
    check = behaviour.check_state(ctx, behaviour.adopt(ctx, None))
    assert (check.outcome, check.require) == (Outcome.REQUIRE, "FOLLOW_PATH")
    assert sight_line(local, check.navigation.target_point, supervisor, MOTION)
    # With no wall, the same explorer plans its view of the supervisor itself.
    open_map, _ = _free_map_with_wall(wall_dx_m=0.12, half_length_m=0.0)
    open_map.grid[:] = open_map.grid[0, 0]
    ctx = _explorer_near(Pose(supervisor[0] + 0.3, supervisor[1], math.pi), open_map, supervisor)
    assert behaviour.check_state(ctx, behaviour.adopt(ctx, None)).outcome is Outcome.CONTINUE


def _terrain(*, wall_column: int | None = None, door_rows: tuple[int, int] = (0, 0)) -> np.ndarray:
    """Known free terrain everywhere, a wall down one column of terrain cells with a door in it if asked."""
    n = GEOMETRY.env_cells // TERRAIN_CELLS
    terrain = np.ones((n, n), dtype=bool)
    if wall_column is not None:
        terrain[:, wall_column] = False
        terrain[door_rows[0]:door_rows[1], wall_column] = True
    return terrain


def test_over_terrain_the_way_back_goes_round_the_wall_into_view_of_the_supervisor():
    # The explorer (7.2, 5.0) and its supervisor (4.8, 5.4) with a wall between at x = 5.6-5.74 m and a
    # door in it 1.4 m north of the supervisor (y = 6.72-7.0 m).
    side = TERRAIN_CELLS * GEOMETRY.cell_m
    straight = CloseLoop().calculate_profit(explorer_request(160))
    assert straight.navigation.waypoints_m == []
    open_ground = CloseLoop().calculate_profit(explorer_request(160, wide_terrain=_terrain()))
    walled = CloseLoop().calculate_profit(explorer_request(160, wide_terrain=_terrain(wall_column=40,
                                                                                      door_rows=(48, 50))))
    for reply in (open_ground, walled):
        end = reply.navigation.waypoints_m[-1]
        assert MOTION.camera_near_m <= math.dist(end, (4.8, 5.4)) <= MOTION.camera_far_m + side
        assert reply.navigation.target_point == (4.8, 5.4)  # the view is still put on the supervisor
    assert walled.navigation.waypoints_m[-1][0] < 40 * side, "on the supervisor's side of the wall"
    assert any(y >= 48 * side - side for _, y in walled.navigation.waypoints_m), "by way of the door"
    assert walled.extra["planned_moves"] > open_ground.extra["planned_moves"], "the detour is paid for"
    assert 0.0 < walled.utility < open_ground.utility
    # No door: no known way into view. The straight approach (and RECONNAISSANCE) is all there is.
    shut = CloseLoop().calculate_profit(explorer_request(160, wide_terrain=_terrain(wall_column=40)))
    assert shut.navigation.waypoints_m == [] and shut.extra["planned_moves"] == straight.extra["planned_moves"]


def test_an_explorer_behind_a_wall_follows_its_way_round_and_progress_counts_along_the_way():
    local, supervisor = _free_map_with_wall(wall_dx_m=0.12, half_length_m=0.5)
    sx, sy = supervisor
    ctx = _explorer_near(Pose(sx + 0.3, sy, math.pi), local, supervisor)
    way = [(sx + 0.3, sy), (sx + 0.3, sy + 0.7), (sx - 0.3, sy + 0.7), (sx - 0.3, sy)]  # round the wall's end
    reply = ProfitReply(behaviour="CLOSE_LOOP", utility=1.0,
                        navigation=NavigationData(target_point=supervisor, navigation_type="accurate",
                                                  waypoints_m=way))
    behaviour = CloseLoop()
    entry = behaviour.adopt(ctx, reply)
    check = behaviour.check_state(ctx, entry)
    assert (check.outcome, check.require) == (Outcome.REQUIRE, "FOLLOW_PATH")
    assert check.navigation.waypoints_m == way and check.navigation.target_point == way[-1]
    # At the first corner the robot is farther from the way's end than it started, in a straight line,
    # but nearer along the way: it drives on rather than searching.
    at_corner = _explorer_near(Pose(sx + 0.3, sy + 0.7, math.pi), local, supervisor)
    check = behaviour.check_state(at_corner, entry)
    assert (check.outcome, check.require) == (Outcome.REQUIRE, "FOLLOW_PATH")
    # Back where it started, it made no progress along the way: it searches.
    check = behaviour.check_state(ctx, entry)
    assert (check.outcome, check.require) == (Outcome.REQUIRE, "RECONNAISSANCE")


def test_an_explorer_that_cannot_plan_a_view_of_its_supervisor_turns_to_face_it():
    # Only a small disc around the explorer and the line to the supervisor are free: no room to manoeuvre.
    local, supervisor = _free_map_with_wall(wall_dx_m=0.12, half_length_m=0.0)
    unknown = LocalMap.empty(GEOMETRY, (6, 6))
    grid = unknown.grid.copy()
    robot = (supervisor[0] + 0.25, supervisor[1])
    ox, oy = GEOMETRY.origin_cells((6, 6))
    ys, xs = np.mgrid[0:84, 0:84]
    x_m, y_m = (xs + ox + 0.5) * GEOMETRY.cell_m, (ys + oy + 0.5) * GEOMETRY.cell_m
    near = np.hypot(x_m - robot[0], y_m - robot[1]) <= 0.07
    between = (np.abs(y_m - supervisor[1]) <= 0.03) & (x_m >= supervisor[0]) & (x_m <= robot[0])
    grid[near | between] = local.grid[0, 0]
    cramped = LocalMap.from_base(GEOMETRY, (6, 6), grid)
    ctx = _explorer_near(Pose(*robot, math.pi / 2), cramped, supervisor)  # facing +y, the supervisor at -x
    behaviour = CloseLoop()
    entry = behaviour.adopt(ctx, None)
    assert behaviour.check_state(ctx, entry).outcome is Outcome.CONTINUE
    move = behaviour.next_move(ctx, entry)
    assert move is not None and (move.kind, move.direction) == ("rotate", 1)  # left, towards -x
    assert not entry.state_as(CloseLoopState).in_view
    facing = dataclasses.replace(ctx, pose=Pose(*robot, math.pi))
    assert behaviour.next_move(facing, entry) is None and entry.state_as(CloseLoopState).in_view  # faces it: look


# ------------------------------------------------------------ RECONNAISSANCE (5.2.3)

def test_reconnaissance_searches_circles_a_camera_range_apart_starting_nearest_the_robot():
    centre, start = (5.0, 5.0), (6.0, 5.0)
    points = search_points(centre, start, MOTION)
    radii = sorted({round(math.hypot(x - centre[0], y - centre[1]), 6) for x, y in points})
    assert radii == [round(MOTION.camera_far_m, 6), round(2 * MOTION.camera_far_m, 6)]
    assert points[0] == min(points[:3], key=lambda p: math.hypot(p[0] - start[0], p[1] - start[1]))
    gaps = [math.dist(a, b) for a, b in pairwise(points) if
            round(math.dist(a, centre), 6) == round(math.dist(b, centre), 6)]
    assert max(gaps) <= 2 * MOTION.camera_far_m + 1e-9
    assert rotations_per_turn(MOTION) * abs(MOTION.rotation_left.delta_orient_rad) >= 2 * math.pi


def test_a_bump_while_searching_skips_to_the_next_search_point_rather_than_ending_the_search():
    control = BehaviourControl(default_registry(), ["RECONNAISSANCE", "FOLLOW_PATH"])
    ctx = _explorer_seeing(1, [])
    control.push(ctx, "RECONNAISSANCE", "the supervisor is not in view",
                 navigation=NavigationData(target_point=(5.3, 5.0), navigation_type="follow_path"))
    search = control.top
    # turning
    search.state = ReconnaissanceState(points=search_points((5.3, 5.0), (5.0, 5.0), MOTION), point=0, turned=2)
    bumped = dataclasses.replace(_explorer_seeing(2, []), contact=True)
    control.process(bumped)
    assert control.has("RECONNAISSANCE") and search.state_as(ReconnaissanceState).point == 1
    assert control.top.name == "FOLLOW_PATH"  # on its way to the next point


# ------------------------------------------------------------ SUPERVISION (fig. 5.6) and fig. 5.5

def test_supervision_values_an_unexplored_area_around_the_robot():
    reply = Supervision().calculate_profit(request("SUPERVISION"))
    assert reply.utility > 0.0
    assert reply.extra["partner_moves"] > 0 and reply.extra["supervisor_cost"] > 0
    x, y = reply.navigation.target_point
    assert math.hypot(x - 5.0, y - 5.0) < 1.5  # an area near the robot, not across the floor


def test_over_terrain_supervision_proposes_only_areas_centred_on_ground_the_robot_can_reach():
    n = GEOMETRY.env_cells // TERRAIN_CELLS
    anywhere = Supervision().calculate_profit(request("SUPERVISION"))
    ground = np.zeros((n, n), dtype=bool)
    ground[30:42, 30:42] = True  # known free ground around the robot: 4.2-5.9 m a side
    here_only = Supervision().calculate_profit(request("SUPERVISION", wide_terrain=ground))
    assert here_only.utility > 0.0
    x, y = here_only.navigation.target_point
    side = TERRAIN_CELLS * GEOMETRY.cell_m
    assert 30 * side <= x < 42 * side and 30 * side <= y < 42 * side
    assert here_only.evaluated < anywhere.evaluated
    walled = ground.copy()
    walled[:, 36] = False  # a wall through the robot's terrain cell's column: only its own side is reached
    west = Supervision().calculate_profit(request("SUPERVISION", x_m=35.5 * side, wide_terrain=walled))
    assert west.navigation.target_point[0] < 36 * side


def test_supervision_proposes_no_area_that_crowds_a_coalition_there_is():
    # The arbiter fills no proposal whose area crowds a coalition's: SUPERVISION offers the best area it can get.
    free = Supervision().calculate_profit(request("SUPERVISION"))
    taken = CoalitionRegion(*free.navigation.target_point)
    other = Supervision().calculate_profit(request("SUPERVISION", taken_areas=[taken]))
    assert 0.0 < other.utility <= free.utility
    assert not crowds(CoalitionRegion(*other.navigation.target_point), taken, cell_m=GEOMETRY.cell_m)
    assert other.evaluated < free.evaluated
    ctx = RobotContext(rid="r1", tick=10, pose=Pose(5.0, 5.0, 0.0), cov_xy_m2=np.zeros((2, 2)), error_cells2=0.0,
                       battery=1.0, local_map=LocalMap.empty(GEOMETRY, GEOMETRY.index_for(5.0, 5.0)), motion=MOTION,
                       robot_toml=ROBOT_TOML, economy=ECONOMY, taken_areas=[taken])
    assert Supervision().profit_request(ctx).taken_areas == [taken]  # what the robot read from the arbiter
    # Coalitions all round the robot leave it nothing to propose.
    side = CoalitionRegion(0.0, 0.0).side_cells * GEOMETRY.cell_m
    ring = [CoalitionRegion(5.0 + dx * side / 2, 5.0 + dy * side / 2) for dx in (-1, 0, 1) for dy in (-1, 0, 1)]
    assert Supervision().calculate_profit(request("SUPERVISION", taken_areas=ring)).utility == 0.0


def test_supervision_is_worth_nothing_where_everything_is_explored():
    explored = request("SUPERVISION", wide_mapped=np.ones((N, N), np.float32))
    assert Supervision().calculate_profit(explored).utility == 0.0


def proposal_near(x_m: float, y_m: float, *, seq: int = 1) -> Proposal:
    return Proposal(supervisor="r2", seq=seq, pose=PoseData(x_m, y_m, 0.0), cov_xy_m2=np.eye(2) * 1e-4,
                    error_cells2=0.25, region=CoalitionRegion(centre_x_m=x_m, centre_y_m=y_m), expiry_tick=10,
                    supervisor_cost=40.0)


def test_robots_bid_on_proposals_near_them_and_only_once():
    view = OpenProposals(tick=2, proposals=[proposal_near(5.3, 5.3, seq=1), proposal_near(1.0, 9.0, seq=2)],
                         coalitions=[])
    # (1, 9) is more than JOIN_REACH supervision-area sides from x = 9.9 m: too far to be a landmark.
    worried = request("WIDE_AREA_EXPLORATION", x_m=9.9, y_m=5.0, sigma_m=0.06)
    bids = bids_for(worried, view, seq=7, already=set())
    assert [b.proposal_id for b in bids] == ["r2:1"]
    assert 0.05 <= bids[0].value <= 0.95 and bids[0].bidder == "r1" and bids[0].seq == 7
    assert bids_for(worried, view, seq=8, already={"r2:1"}) == []


def test_a_robot_does_not_bid_on_an_area_it_left_lately_with_nothing_to_do_there():
    member = CoalitionMember(rid="r1", robot_toml=ROBOT_TOML, emax=20.0, cell_m=GEOMETRY.cell_m)
    member.left_area((5.3, 5.3), tick=2)
    view = OpenProposals(tick=5, proposals=[proposal_near(5.3, 5.3, seq=1), proposal_near(6.3, 5.3, seq=2)],
                         coalitions=[])
    worried = request("WIDE_AREA_EXPLORATION", x_m=5.6, y_m=5.0, sigma_m=0.06)
    assert "r2:1" in [b.proposal_id for b in bids_for(worried, view, seq=1, already=set())]
    avoided = bids_for(worried, view, seq=1, already=set(), avoid=member.areas_to_avoid(5))
    assert "r2:1" not in [b.proposal_id for b in avoided] and avoided  # the area next door is still worth it
    later = member.areas_to_avoid(2 + LEFT_AREA_TICKS + 1)
    assert later == [] and "r2:1" in [b.proposal_id for b in bids_for(worried, view, seq=1, already=set(),
                                                                       avoid=later)]


def test_fig_5_5_proposes_when_supervision_beats_the_reserve_and_keeps_the_reserve_meanwhile():
    wide = request("WIDE_AREA_EXPLORATION")
    lae = ProfitReply(behaviour="LOCAL_AREA_EXPLORATION", utility=3.0)
    supervision = Supervision().calculate_profit(request("SUPERVISION"))
    result = evaluate_collaboration(role="", replies=[lae, supervision], request=wide, view=None, tick=5, seq=1,
                                    may_propose=True, bid_on=set())
    assert result.adopt is lae
    assert len(result.requests) == 1 and isinstance(result.requests[0], Proposal)
    assert result.requests[0].expiry_tick > 5
    assert result.requests[0].max_explorers == 1  # fig. 3.2 pairs one explorer with a supervisor
    wider = evaluate_collaboration(role="", replies=[lae, supervision], request=wide, view=None, tick=5, seq=1,
                                   may_propose=True, bid_on=set(), max_explorers=3)
    assert wider.requests[0].max_explorers == 3
    waiting = evaluate_collaboration(role="", replies=[lae, supervision], request=wide, view=None, tick=5, seq=1,
                                     may_propose=False, bid_on=set())
    assert waiting.requests == [] and waiting.adopt is lae


def test_a_bidder_values_the_landmark_as_it_will_be_after_its_trip_to_the_area():
    worried = request("WIDE_AREA_EXPLORATION", x_m=5.6, y_m=5.0, sigma_m=0.06)
    there = proposal_near(5.3, 5.3)
    far = dataclasses.replace(there, pose=PoseData(2.3, 5.3, 0.0))  # 3 m to drive, its error growing
    near_estimate, far_estimate = join_estimate(worried, there, seq=1), join_estimate(worried, far, seq=1)
    assert near_estimate is not None
    assert far_estimate is None or far_estimate.utility < near_estimate.utility


def test_a_robot_that_proposes_also_bids_on_a_proposal_already_open():
    # Both robots proposed at once last tick: each also bids on the other's, and the arbiter allocates
    # the fitter coalition and purges the other, rather than both auctions expiring unfilled.
    wide = request("WIDE_AREA_EXPLORATION", x_m=5.6, y_m=5.0, sigma_m=0.06)
    lae = ProfitReply(behaviour="LOCAL_AREA_EXPLORATION", utility=3.0)
    supervision = Supervision().calculate_profit(request("SUPERVISION", x_m=5.6, y_m=5.0))
    view = OpenProposals(tick=5, proposals=[proposal_near(5.3, 5.3, seq=1)], coalitions=[])
    result = evaluate_collaboration(role="", replies=[lae, supervision], request=wide, view=view, tick=5, seq=1,
                                    may_propose=True, bid_on=set())
    proposal, bid = result.requests
    assert isinstance(proposal, Proposal) and bid.proposal_id == "r2:1" and bid.bidder == "r1"
    assert bid.seq > proposal.seq  # every request its own seq
    assert result.adopt is lae


def test_an_inaccurate_robot_makes_no_proposal_a_landmark_must_be_accurate():
    inaccurate = request("SUPERVISION", sigma_m=0.1)
    reply = ProfitReply(behaviour="SUPERVISION", utility=100.0, extra={"supervisor_cost": 5.0})
    reply = dataclasses.replace(reply, navigation=dataclasses.replace(reply.navigation, target_point=(5.0, 5.0)))
    assert proposal_for(inaccurate, reply, seq=1, tick=0) is None
    assert proposal_for(request("SUPERVISION"), reply, seq=1, tick=0) is not None


def test_an_explorer_with_nothing_left_in_its_area_leaves_and_a_supervisor_evaluates_nothing():
    lae = ProfitReply(behaviour="LOCAL_AREA_EXPLORATION", utility=3.0)
    assert evaluate_collaboration(role="explorer", replies=[], request=None, view=None, tick=1, seq=1,
                                  may_propose=True, bid_on=set()).leave
    stays = evaluate_collaboration(role="explorer", replies=[lae], request=None, view=None, tick=1, seq=1,
                                   may_propose=True, bid_on=set())
    assert stays.adopt is lae and not stays.leave
    supervising = evaluate_collaboration(role="supervisor", replies=[lae], request=None, view=None, tick=1, seq=1,
                                         may_propose=True, bid_on=set())
    assert supervising.adopt is None and supervising.requests == []




def test_an_explorer_that_loses_its_supervisor_twice_asks_to_leave_the_coalition():
    coalition = Coalition(coalition_id="r2:1", supervisor="r2", members=["r1"], shares={"r1": 0.5},
                          region=CoalitionRegion(centre_x_m=5.0, centre_y_m=5.0), formed_tick=0)
    local = LocalMap.empty(GEOMETRY, GEOMETRY.index_for(5.0, 5.0))
    ctx = RobotContext(rid="r1", tick=10, pose=Pose(5.0, 5.0, 0.0), cov_xy_m2=np.zeros((2, 2)), error_cells2=0.0,
                       battery=1.0, local_map=local, motion=MOTION, robot_toml=ROBOT_TOML, economy=ECONOMY,
                       coalition=coalition)
    behaviour = CloseLoop()
    entry = behaviour.adopt(ctx, None)
    for _ in range(1, CLOSE_LOOP_MAX_FAILURES):
        behaviour.handle_failure(ctx, entry)
        assert LEAVE_KEY not in ctx.memory
    behaviour.handle_failure(ctx, entry)
    assert ctx.memory[LEAVE_KEY] == "r2:1"


def _supervisor_at_post(sigma_m: float) -> RobotContext:
    coalition = Coalition(coalition_id="r1:1", supervisor="r1", members=["r2"], shares={"r2": 0.5},
                          region=CoalitionRegion(centre_x_m=5.0, centre_y_m=5.0), formed_tick=0)
    cov = np.eye(2) * sigma_m ** 2
    return RobotContext(rid="r1", tick=10, pose=Pose(5.0, 5.0, 0.0), cov_xy_m2=cov,
                        error_cells2=(sigma_m / GEOMETRY.cell_m) ** 2, battery=1.0,
                        local_map=LocalMap.empty(GEOMETRY, GEOMETRY.index_for(5.0, 5.0)), motion=MOTION,
                        robot_toml=ROBOT_TOML, economy=ECONOMY, coalition=coalition)


def test_a_supervisor_too_uncertain_for_any_partner_to_close_on_leaves_rather_than_stand():
    # At 2 cm a side (1 cell²) it is a landmark; at 7 cm (12 cells², under emax 20) an explorer at emax
    # would not halve its error on it, so no partner would ever close its loop there.
    assert closable_at_emax(np.eye(2) * 0.02 ** 2, ROBOT_TOML, emax_cells2=20.0, cell_m=GEOMETRY.cell_m)
    assert not closable_at_emax(np.eye(2) * 0.07 ** 2, ROBOT_TOML, emax_cells2=20.0, cell_m=GEOMETRY.cell_m)
    behaviour = Supervision()
    ctx = _supervisor_at_post(0.02)
    entry = behaviour.adopt(ctx, None)
    assert behaviour.check_state(ctx, entry).outcome is Outcome.CONTINUE and ctx.at_destination
    ctx = _supervisor_at_post(0.07)
    entry = behaviour.adopt(ctx, None)
    check = behaviour.check_state(ctx, entry)
    assert check.outcome is Outcome.FAILURE and "landmark" in check.message and not ctx.at_destination
    behaviour.handle_failure(ctx, entry)
    assert ctx.memory[LEAVE_KEY] == "r1:1"  # the robot leaves the coalition: its partner is told


def _explorer_seeing(tick: int, sightings: list) -> RobotContext:
    coalition = Coalition(coalition_id="r2:1", supervisor="r2", members=["r1"], shares={"r1": 0.5},
                          region=CoalitionRegion(centre_x_m=5.0, centre_y_m=5.0), formed_tick=0)
    return RobotContext(rid="r1", tick=tick, pose=Pose(5.0, 5.0, 0.01 * tick), cov_xy_m2=np.eye(2) * 1e-3,
                        error_cells2=2.5, battery=1.0, local_map=LocalMap.empty(GEOMETRY, GEOMETRY.index_for(5.0, 5.0)),
                        motion=MOTION, robot_toml=ROBOT_TOML, economy=ECONOMY, coalition=coalition,
                        sightings=sightings, supervisor_state=RobotState(
                            rid="r2", tick=tick, pose=PoseData(5.3, 5.0, 0.0), cov_xy_m2=np.eye(2) * 1e-5,
                            error_cells2=0.025, behaviour="SUPERVISION", is_at_destination=True), **trail(60))


def test_an_explorer_stands_still_for_several_views_of_its_supervisor_then_closes_on_all():
    behaviour = CloseLoop()
    entry = behaviour.adopt(_explorer_seeing(0, []), None)
    for tick in range(1, VIEWS_PER_CLOSE):
        ctx = _explorer_seeing(tick, [RobotSighting(rid="r2", x_m=0.3 + 0.001 * tick, y_m=0.0, theta_rad=0.0)])
        for _ in range(3):  # the robot may look again within an iteration: one view per iteration
            assert behaviour.check_state(ctx, entry).outcome is Outcome.CONTINUE
        assert behaviour.next_move(ctx, entry) is None  # standing still
        assert ctx.loop_closes == []
    ctx = _explorer_seeing(VIEWS_PER_CLOSE, [RobotSighting(rid="r2", x_m=0.3, y_m=0.0, theta_rad=0.0)])
    assert behaviour.check_state(ctx, entry).outcome is Outcome.SUCCESS
    (supervisor, views), = ctx.loop_closes
    assert supervisor == "r2" and len(views) == VIEWS_PER_CLOSE
    assert [pose.theta_rad for _, pose in views] == pytest.approx([0.01 * t for t in range(1, VIEWS_PER_CLOSE + 1)])


def test_a_supervisor_that_leaves_the_view_is_closed_on_with_the_views_taken():
    behaviour = CloseLoop()
    entry = behaviour.adopt(_explorer_seeing(0, []), None)
    ctx = _explorer_seeing(1, [RobotSighting(rid="r2", x_m=0.3, y_m=0.0, theta_rad=0.0),
                               RobotSighting(rid="r3", x_m=0.4, y_m=0.1, theta_rad=0.0)])
    assert behaviour.check_state(ctx, entry).outcome is Outcome.CONTINUE
    ctx = _explorer_seeing(2, [RobotSighting(rid="r3", x_m=0.4, y_m=0.1, theta_rad=0.0)])  # only another robot
    assert behaviour.check_state(ctx, entry).outcome is Outcome.SUCCESS
    (supervisor, views), = ctx.loop_closes
    assert supervisor == "r2" and [s.rid for s, _ in views] == ["r2"]


def test_a_loop_is_closed_only_on_a_supervisor_much_more_accurate_than_the_explorer():
    explorer = np.eye(2) * 0.06 ** 2  # 9 cells^2
    assert worth_closing(explorer, np.eye(2) * 0.01 ** 2, ROBOT_TOML, heading_rad=0.3, cell_m=0.02)
    assert not worth_closing(explorer, np.eye(2) * 0.05 ** 2, ROBOT_TOML, heading_rad=0.3, cell_m=0.02)
    # Seen, but no better than the explorer: CLOSE_LOOP fails rather than spread the supervisor's error.
    behaviour = CloseLoop()
    entry = behaviour.adopt(_explorer_seeing(0, []), None)
    seen = [RobotSighting(rid="r2", x_m=0.3, y_m=0.0, theta_rad=0.0)]
    poor = RobotState(rid="r2", tick=0, pose=PoseData(5.3, 5.0, 0.0), cov_xy_m2=np.eye(2) * 0.05 ** 2,
                      error_cells2=6.25, behaviour="SUPERVISION", is_at_destination=True)
    for tick in range(1, VIEWS_PER_CLOSE):
        assert behaviour.check_state(dataclasses.replace(_explorer_seeing(tick, seen), supervisor_state=poor),
                                     entry).outcome is Outcome.CONTINUE
    ctx = dataclasses.replace(_explorer_seeing(VIEWS_PER_CLOSE, seen), supervisor_state=poor,
                              cov_xy_m2=np.eye(2) * 0.03 ** 2)
    assert behaviour.check_state(ctx, entry).outcome is Outcome.FAILURE
    assert ctx.loop_closes == []
