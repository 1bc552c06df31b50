"""The three view planners of 4.2.4: accurate IK (fig. 4.10), hill climbing (fig. 4.13), simple."""

import math

import pytest

from agora.robot_core.geometry import Pose
from agora.robot_core.motion import Move, default_robot_file, load_robot_file
from agora.robot_core.planning.accurate import plan_view_accurate
from agora.robot_core.planning.hill_climbing import escape_move, plan_view_hill_climbing
from agora.robot_core.planning.select import PLANNERS, plan_for
from agora.robot_core.planning.simple import ViewPlan, view_centre

MOTION = load_robot_file(default_robot_file())
LEEWAY_M = 0.07
POSE = Pose(1.0, 1.0, 0.3)


def open_ground(start: tuple[float, float], end: tuple[float, float]) -> bool:
    return True


def nowhere(start: tuple[float, float], end: tuple[float, float]) -> bool:
    return False


def targets_around(pose: Pose, radii_m: tuple[float, ...], *, step_deg: int = 30) -> list[tuple[float, float]]:
    return [(pose.x_m + r * math.cos(pose.theta_rad + math.radians(b)),
             pose.y_m + r * math.sin(pose.theta_rad + math.radians(b)))
            for r in radii_m for b in range(0, 360, step_deg)]


GRID = targets_around(POSE, (0.25, 0.35, 0.45, 0.55, 0.65, 0.8))


def replay(pose: Pose, moves: tuple[Move, ...]) -> list[Pose]:
    poses = []
    for move in moves:
        pose = MOTION.expected_pose(pose, move)
        poses.append(pose)
    return poses


def replayed_error(pose: Pose, plan: ViewPlan, target: tuple[float, float]) -> float:
    final = (replay(pose, plan.moves) or [pose])[-1]
    cx, cy = view_centre(final, MOTION)
    return math.hypot(cx - target[0], cy - target[1])


@pytest.fixture(scope="module")
def grid_plans() -> dict[str, list[ViewPlan | None]]:
    # The full three-pair search here; PLANNERS["accurate"] is tuned for local-area targets (below).
    planners = {**PLANNERS, "accurate": plan_view_accurate}
    return {name: [planner(POSE, target, MOTION, leeway_m=LEEWAY_M, is_clear=open_ground) for target in GRID]
            for name, planner in planners.items()}


def test_the_local_area_accurate_planner_reaches_every_grid_target_at_the_exploration_leeway():
    from agora.robot_core.behaviours.local_area_exploration import LEEWAY_M as EXPLORATION_LEEWAY_M

    for target in GRID:
        plan = PLANNERS["accurate"](POSE, target, MOTION, leeway_m=EXPLORATION_LEEWAY_M, is_clear=open_ground)
        assert plan is not None and plan.view_error_m <= EXPLORATION_LEEWAY_M, target


def test_accurate_plans_view_every_target_within_the_leeway_in_dead_reckoning(grid_plans):
    for target, plan in zip(GRID, grid_plans["accurate"], strict=True):
        assert plan is not None, f"no plan for {target}"
        # The plan is exactly what the robot's dead reckoning predicts, move by move.
        assert list(plan.poses) == replay(POSE, plan.moves)
        assert all(isinstance(m.burst_us, int) and 0 <= m.burst_us <= MOTION.max_burst_us for m in plan.moves)
        assert replayed_error(POSE, plan, target) == pytest.approx(plan.view_error_m, abs=1e-12)
        assert plan.view_error_m <= LEEWAY_M


def test_accurate_plans_use_no_more_moves_than_the_other_planners(grid_plans):
    accurate = grid_plans["accurate"]
    for name in ("simple", "hill_climbing"):
        other = grid_plans[name]
        both = [(a, o) for a, o in zip(accurate, other, strict=True) if a is not None and o is not None]
        assert both, f"{name} found no plan at all"
        assert sum(len(a.moves) for a, _ in both) <= sum(len(o.moves) for _, o in both)
    # Where the others fail (targets behind, or nearer than the view distance), it still plans.
    assert sum(p is None for p in grid_plans["simple"]) > 0
    assert sum(p is None for p in grid_plans["hill_climbing"]) > 0


def test_accurate_plans_work_from_any_heading():
    pose = Pose(-2.0, 3.0, 3.05)  # headings wrap through ±pi on the way
    for target in targets_around(pose, (0.3, 0.6), step_deg=45):
        plan = plan_view_accurate(pose, target, MOTION, leeway_m=LEEWAY_M, is_clear=open_ground)
        assert plan is not None
        assert replayed_error(pose, plan, target) <= LEEWAY_M


def test_a_target_already_in_view_needs_no_moves():
    plan = plan_view_accurate(POSE, view_centre(POSE, MOTION), MOTION, leeway_m=LEEWAY_M, is_clear=nowhere)
    assert plan == ViewPlan(moves=(), poses=(), view_error_m=pytest.approx(0.0, abs=1e-12))


@pytest.mark.parametrize("steps", [1, 2, -1, -3])
def test_a_target_at_view_distance_is_reached_by_rotations_only(steps):
    turned = replay(POSE, (Move.rotate(1 if steps > 0 else -1),) * abs(steps))[-1]
    target = view_centre(turned, MOTION)
    # Rotations turn on the spot: no forward move is needed, so is_clear is never asked.
    plan = plan_view_accurate(POSE, target, MOTION, leeway_m=LEEWAY_M, is_clear=nowhere)
    assert plan is not None
    assert plan.moves == (Move.rotate(1 if steps > 0 else -1),) * abs(steps)
    assert plan.view_error_m < 1e-9


def test_accurate_plans_never_cross_a_wall():
    wall_x = POSE.x_m + 0.25
    body_m = MOTION.body_radius_m

    def this_side(start: tuple[float, float], end: tuple[float, float]) -> bool:
        return max(start[0], end[0]) < wall_x - body_m

    planned = rerouted = 0
    for target in targets_around(POSE, (0.3, 0.45, 0.6, 0.75)):
        plan = plan_view_accurate(POSE, target, MOTION, leeway_m=LEEWAY_M, is_clear=this_side)
        if plan is None:
            continue
        planned += 1
        previous = POSE
        for move, after in zip(plan.moves, replay(POSE, plan.moves), strict=True):
            if move.kind == "forward":
                assert this_side((previous.x_m, previous.y_m), (after.x_m, after.y_m))
            previous = after
        assert replayed_error(POSE, plan, target) <= LEEWAY_M
        free = plan_view_accurate(POSE, target, MOTION, leeway_m=LEEWAY_M, is_clear=open_ground)
        rerouted += free is not None and free.moves != plan.moves
    assert planned >= 30
    assert rerouted >= 1  # some plans had to avoid the wall, not just happen to


def test_accurate_planner_gives_up_when_nothing_is_clear():
    for target in targets_around(POSE, (0.55, 0.8), step_deg=60):
        assert plan_view_accurate(POSE, target, MOTION, leeway_m=LEEWAY_M, is_clear=nowhere) is None


def test_accurate_planner_gives_up_on_targets_out_of_reach():
    far = (POSE.x_m + 3.0, POSE.y_m)
    assert plan_view_accurate(POSE, far, MOTION, leeway_m=LEEWAY_M, is_clear=open_ground) is None


def test_hill_climbing_reaches_a_target_ahead_and_its_plan_is_dead_reckoning():
    target = (POSE.x_m + 0.6 * math.cos(POSE.theta_rad), POSE.y_m + 0.6 * math.sin(POSE.theta_rad))
    plan = plan_view_hill_climbing(POSE, target, MOTION, leeway_m=LEEWAY_M, is_clear=open_ground)
    assert plan is not None and plan.moves
    assert list(plan.poses) == replay(POSE, plan.moves)
    assert replayed_error(POSE, plan, target) == pytest.approx(plan.view_error_m, abs=1e-12)
    assert plan.view_error_m <= LEEWAY_M


def test_hill_climbing_gives_up_when_nothing_is_clear():
    # Targets beyond the view distance can only be viewed after driving.
    for target in targets_around(POSE, (0.55, 0.8)):
        assert plan_view_hill_climbing(POSE, target, MOTION, leeway_m=LEEWAY_M, is_clear=nowhere) is None


def test_a_stuck_hill_climber_drives_away_when_it_can_and_turns_when_it_cannot():
    # Within reach but off to the side by less than a rotation step: no single
    # greedy move improves, so the climber is stuck (the case of 4.2.4).
    stuck = [t for t in GRID if plan_view_hill_climbing(POSE, t, MOTION, leeway_m=0.04, is_clear=open_ground) is None]
    assert stuck, "the grid has targets a greedy climber cannot view at a tight leeway"
    away = escape_move(POSE, MOTION, is_clear=open_ground)
    assert away.kind == "forward" and away.burst_us == MOTION.max_burst_us
    assert escape_move(POSE, MOTION, is_clear=nowhere) == Move.rotate(1)


def test_plan_for_selects_the_named_planner():
    target = GRID[20]
    for name, planner in PLANNERS.items():
        assert plan_for(name, POSE, target, MOTION, leeway_m=0.15, is_clear=open_ground) == \
            planner(POSE, target, MOTION, leeway_m=0.15, is_clear=open_ground)
    assert set(PLANNERS) == {"simple", "accurate", "hill_climbing"}


def test_plan_for_an_unknown_type_names_the_known_ones():
    with pytest.raises(ValueError, match="nope") as info:
        plan_for("nope", POSE, GRID[0], MOTION, leeway_m=0.15, is_clear=open_ground)
    for name in ("simple", "accurate", "hill_climbing"):
        assert name in str(info.value)
