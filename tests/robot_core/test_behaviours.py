"""The behaviour interface, registry, stack (fig. 2.2) and LOCAL_AREA_EXPLORATION (4.2.4)."""

from __future__ import annotations

import sys
import textwrap

import numpy as np
import pytest

from agora.robot_core.behaviours import default_registry
from agora.robot_core.behaviours.base import (
    Behaviour,
    BehaviourRegistry,
    Check,
    Outcome,
    RobotContext,
    StackOp,
)
from agora.robot_core.behaviours.follow_path import FollowPathState
from agora.robot_core.behaviours.local_area_exploration import LocalAreaExploration, LocalAreaState
from agora.robot_core.cells import UNMAPPED
from agora.robot_core.control import MAX_INTERRUPTIONS, BehaviourControl
from agora.robot_core.geometry import Pose
from agora.robot_core.local_map import LocalMap
from agora.robot_core.motion import Move
from agora.schemas.compute import Economy, NavigationData
from tests.robot_core.common import FREE, GEOMETRY, MOTION, OCC, ROBOT_TOML


def ctx_for(grid: np.ndarray, pose: Pose, *, tick: int = 1, others=(), standing=frozenset(), contact=False,
            memory=None) -> RobotContext:
    local = LocalMap.from_base(GEOMETRY, (1, 1), grid)
    return RobotContext(rid="r1", tick=tick, pose=pose, cov_xy_m2=np.zeros((2, 2)), error_cells2=0.0, battery=1.0,
                        local_map=local, motion=MOTION, robot_toml=ROBOT_TOML, economy=Economy(),
                        others_m=list(others), standing=standing, contact=contact,
                        memory={} if memory is None else memory)


def known_disc(radius_cells: int = 24) -> np.ndarray:
    """A local map (1, 1) mapped free around its centre, unmapped elsewhere."""
    grid = np.full((84, 84), UNMAPPED, dtype=np.uint8)
    yy, xx = np.mgrid[0:84, 0:84]
    grid[(xx - 42) ** 2 + (yy - 42) ** 2 <= radius_cells ** 2] = FREE
    return grid


CENTRE = Pose((28 + 42) * 0.02, (28 + 42) * 0.02, 0.0)


class Probe(Behaviour):
    name = "PROBE"
    level = "low"

    def triggered(self, ctx):
        return ctx.memory.get("trigger", False)

    def check_state(self, ctx, entry):
        return Check(Outcome.SUCCESS) if ctx.memory.get("probe_done") else Check(Outcome.CONTINUE)

    def next_move(self, ctx, entry):
        return Move.rotate(1)


class Quitter(Behaviour):
    name = "QUITTER"
    profit_centric = True

    def calculate_profit(self, request):
        from agora.schemas.compute import ProfitReply

        return ProfitReply(behaviour=self.name, utility=1e9)

    def check_state(self, ctx, entry):
        return Check(Outcome.FAILURE, "gave up") if ctx.memory.get("quit") else Check(Outcome.CONTINUE)

    def handle_failure(self, ctx, entry):
        return StackOp.CLEAR


def test_registry_refuses_duplicates_and_unknown_names():
    registry = BehaviourRegistry()
    registry.register(Probe)
    registry.register(Probe)  # the same class again is harmless

    class OtherProbe(Behaviour):
        name = "PROBE"

    with pytest.raises(ValueError, match="already registered"):
        registry.register(OtherProbe)
    with pytest.raises(ValueError, match="unknown behaviour 'NOPE'"):
        registry.create("NOPE")


def test_registry_discovers_entry_point_behaviours(tmp_path, monkeypatch):
    package = tmp_path / "agora_extra"
    package.mkdir()
    (package / "__init__.py").write_text(textwrap.dedent("""
        from agora.robot_core.behaviours.base import Behaviour

        class Wander(Behaviour):
            name = "WANDER"
    """))
    dist = tmp_path / "agora_extra-1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: agora-extra\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text("[agora.behaviours]\nwander = agora_extra:Wander\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    registry = default_registry()
    assert "WANDER" in registry.names() and "LOCAL_AREA_EXPLORATION" in registry.names()
    sys.modules.pop("agora_extra", None)


def _control(*names: str) -> BehaviourControl:
    registry = default_registry(discover=False)
    registry.register(Probe)
    registry.register(Quitter)
    return BehaviourControl(registry, list(names))


def test_low_level_behaviour_is_pushed_above_and_pop_resumes_the_high_level_one():
    control = _control("QUITTER", "PROBE")
    memory: dict = {}
    ctx = ctx_for(known_disc(), CENTRE, memory=memory)
    control.process(ctx)
    assert control.needs_evaluation()
    control.choose(ctx, [r for r in (control.evaluate_locally(q) for q in control.profit_requests(ctx))])
    assert [e.name for e in control.stack] == ["AVAILABLE", "QUITTER"]
    memory["trigger"] = True
    control.process(ctx)
    assert [e.name for e in control.stack] == ["AVAILABLE", "QUITTER", "PROBE"]
    assert control.act(ctx) == Move.rotate(1) and control.current_high_level.name == "QUITTER"
    memory["trigger"], memory["probe_done"] = False, True
    control.process(ctx)
    assert [e.name for e in control.stack] == ["AVAILABLE", "QUITTER"]


def test_a_behaviour_that_low_level_behaviours_keep_interrupting_fails_as_blocked():
    """A path leading into the danger zone again each time the robot turned away: a livelock
    unless the behaviour below gives up."""
    control = _control("QUITTER", "PROBE")
    memory: dict = {"trigger": True, "probe_done": True}  # PROBE finishes at once and triggers again
    ctx = ctx_for(known_disc(), CENTRE, memory=memory)
    control.choose(ctx, [control.evaluate_locally(q) for q in control.profit_requests(ctx)])
    for _ in range(MAX_INTERRUPTIONS):
        control.process(ctx)
        assert [e.name for e in control.stack] == ["AVAILABLE", "QUITTER", "PROBE"]
    control.process(ctx)
    assert [e.name for e in control.stack] == ["AVAILABLE"]
    failure = next(e for e in control.events if e.kind == "failure")
    assert failure.behaviour == "QUITTER"
    assert failure.message == f"interrupted by PROBE {MAX_INTERRUPTIONS} times: blocked"


def test_a_failure_can_clear_the_whole_stack_back_to_available():
    control = _control("QUITTER", "PROBE")
    memory: dict = {"trigger": True}
    ctx = ctx_for(known_disc(), CENTRE, memory=memory)
    control.choose(ctx, [control.evaluate_locally(q) for q in control.profit_requests(ctx)])
    control.process(ctx)
    assert [e.name for e in control.stack][-1] == "PROBE"
    control.stack.pop()  # PROBE done; now QUITTER fails and clears
    memory.update(trigger=False, quit=True)
    control.process(ctx)
    assert [e.name for e in control.stack] == ["AVAILABLE"]
    assert any(e.kind == "clear" for e in control.events)


def test_nothing_is_adopted_when_no_behaviour_is_profitable():
    control = _control("LOCAL_AREA_EXPLORATION")
    grid = np.full((84, 84), FREE, dtype=np.uint8)  # everything already mapped
    ctx = ctx_for(grid, CENTRE)
    replies = [control.evaluate_locally(q) for q in control.profit_requests(ctx)]
    assert replies[0].utility == 0.0
    assert control.choose(ctx, replies) is None and control.needs_evaluation()


def test_exploration_picks_a_reachable_target_with_unmapped_cells():
    reply = LocalAreaExploration().calculate_profit(ctx_for(known_disc(), CENTRE).profit_request(
        "LOCAL_AREA_EXPLORATION"))
    assert reply.utility > 0 and reply.target is not None
    assert reply.profit.gross_profit > 0 and 0 < reply.profit.probability_of_success <= 1
    assert reply.profit.resource_cost > 0 and reply.extra["planned_moves"] >= 1
    assert reply.extra["expected_error_cells2"] < Economy().emax


def test_unmapped_cells_hidden_behind_a_wall_are_worth_nothing():
    """Only cells the camera could see count: a wall hides what is behind it."""
    grid = known_disc(30)
    walled = grid.copy()
    walled[:, 60] = OCC  # a wall east of the robot, unmapped space behind it
    walled[:, 61:] = UNMAPPED
    open_reply = LocalAreaExploration().calculate_profit(ctx_for(grid, CENTRE).profit_request(
        "LOCAL_AREA_EXPLORATION"))
    walled_reply = LocalAreaExploration().calculate_profit(ctx_for(walled, CENTRE).profit_request(
        "LOCAL_AREA_EXPLORATION"))
    assert open_reply.utility > 0
    if walled_reply.target is not None:
        target_x = GEOMETRY.target_centre_m((1, 1), walled_reply.target)[0]
        assert target_x < (28 + 60) * 0.02


def test_another_robot_nearer_to_a_target_lowers_its_probability():
    alone = LocalAreaExploration().calculate_profit(ctx_for(known_disc(), CENTRE).profit_request(
        "LOCAL_AREA_EXPLORATION"))
    target = alone.navigation.target_point
    crowded = LocalAreaExploration().calculate_profit(
        ctx_for(known_disc(), CENTRE, others=[("r2", target[0], target[1])]).profit_request(
            "LOCAL_AREA_EXPLORATION"))
    assert crowded.target != alone.target or crowded.utility < alone.utility


def test_a_failed_target_is_not_offered_again_for_a_while():
    memory: dict = {}
    behaviour = LocalAreaExploration()
    ctx = ctx_for(known_disc(), CENTRE, memory=memory)
    first = behaviour.calculate_profit(behaviour.profit_request(ctx))
    entry = behaviour.adopt(ctx, first)
    assert behaviour.handle_failure(ctx, entry) is StackOp.POP
    second = behaviour.calculate_profit(behaviour.profit_request(ctx))
    assert second.target != first.target
    later = ctx_for(known_disc(), CENTRE, tick=1000, memory=memory)
    assert behaviour.calculate_profit(behaviour.profit_request(later)).target == first.target


def test_a_view_that_maps_nothing_fails_its_target_even_where_the_target_holds_a_wall():
    """A wall nearer than the camera's near range hides the whole footprint and never gets mapped:
    such a view must not count as done, or the robot is sent back to the same view forever."""
    behaviour = LocalAreaExploration()
    ctx = ctx_for(known_disc(), CENTRE)
    reply = behaviour.calculate_profit(behaviour.profit_request(ctx))
    ix0, iy0 = GEOMETRY.target_origin_cells((1, 1), reply.target)
    mx0, my0 = GEOMETRY.origin_cells((1, 1))
    ctx.local_map.grid[iy0 - my0, ix0 - mx0] = OCC  # the target holds a wall
    entry = behaviour.adopt(ctx, reply)
    entry.state_as(LocalAreaState).viewed = True
    check = behaviour.check_state(ctx, entry)
    assert check.outcome is Outcome.FAILURE and "nothing new" in check.message
    unmapped = np.argwhere(ctx.local_map.grid == UNMAPPED)[:20]
    ctx.local_map.grid[unmapped[:, 0], unmapped[:, 1]] = FREE  # this time the view mapped something
    assert behaviour.check_state(ctx, entry).outcome is Outcome.SUCCESS


def test_avoid_collision_turns_away_from_a_robot_ahead_and_then_yields():
    control = BehaviourControl(default_registry(discover=False), ["LOCAL_AREA_EXPLORATION", "AVOID_COLLISION"])
    ahead = [("r2", CENTRE.x_m + 0.2, CENTRE.y_m + 0.05)]
    ctx = ctx_for(known_disc(), CENTRE, others=ahead)
    control.process(ctx)
    assert control.top.name == "AVOID_COLLISION"
    assert control.act(ctx) == Move.rotate(-1)  # the threat is to the left: turn right
    clear = ctx_for(known_disc(), CENTRE, others=[("r2", CENTRE.x_m - 0.3, CENTRE.y_m)])
    control.process(clear)
    assert control.top.name == "AVAILABLE"


def test_a_bump_fails_the_current_behaviour():
    control = _control("QUITTER")
    ctx = ctx_for(known_disc(), CENTRE)
    control.choose(ctx, [control.evaluate_locally(q) for q in control.profit_requests(ctx)])
    control.process(ctx_for(known_disc(), CENTRE, contact=True))
    assert control.top.name == "AVAILABLE"
    assert control.events[-2].kind == "failure" and control.events[-2].message == "contact"


def test_nobody_turns_away_from_a_robot_that_stands_still():
    """A robot stopped for good, or a supervisor at its post, is an obstacle the planners keep off
    (the navigation map draws it): turning away each time the path leads past it only undoes them."""
    ahead = [("r2", CENTRE.x_m + 0.2, CENTRE.y_m + 0.05)]
    control = BehaviourControl(default_registry(discover=False), ["LOCAL_AREA_EXPLORATION", "AVOID_COLLISION"])
    control.process(ctx_for(known_disc(), CENTRE, others=ahead, standing=frozenset({"r2"})))
    assert control.top.name == "AVAILABLE"
    control.process(ctx_for(known_disc(), CENTRE, others=ahead, standing=frozenset({"r3"})))
    assert control.top.name == "AVOID_COLLISION"  # a robot that drives is a collision risk


def test_a_bump_does_not_end_follow_path_which_plans_around_it():
    control = _control("QUITTER", "FOLLOW_PATH")
    ctx = ctx_for(known_disc(), CENTRE)
    goal = NavigationData(target_point=(CENTRE.x_m + 0.3, CENTRE.y_m), navigation_type="follow_path", leeway_m=0.05)
    control.push(ctx, "FOLLOW_PATH", "a test trip", navigation=goal)
    control.process(ctx_for(known_disc(), CENTRE, tick=2, contact=True))
    assert control.top.name == "FOLLOW_PATH"
    assert not any(e.kind == "failure" for e in control.events)


def test_one_bump_is_dealt_with_once_however_often_the_stack_is_checked_in_that_iteration():
    # The robot checks the stack again after a re-evaluation in the same iteration: the bump FOLLOW_PATH
    # already planned around must not fail the behaviour that pushed it, nor count twice.
    control = _control("QUITTER", "FOLLOW_PATH")
    ctx = ctx_for(known_disc(), CENTRE)
    control.choose(ctx, [control.evaluate_locally(q) for q in control.profit_requests(ctx)])
    goal = NavigationData(target_point=(CENTRE.x_m + 0.3, CENTRE.y_m), navigation_type="follow_path", leeway_m=0.05)
    control.push(ctx, "FOLLOW_PATH", "a test trip", navigation=goal)
    bumped = ctx_for(known_disc(), CENTRE, tick=2, contact=True)
    control.process(bumped)
    control.process(bumped)
    assert [e.name for e in control.stack] == ["AVAILABLE", "QUITTER", "FOLLOW_PATH"]
    assert control.top.state_as(FollowPathState).contacts == 1
    assert not any(e.kind == "failure" for e in control.events)
