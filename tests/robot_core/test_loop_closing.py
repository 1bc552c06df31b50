"""Loop closing with map adjustment (5.2.3) and relative localisation (5.2.1), on paths driven
by the simulator's calibrated motion noise and dead-reckoned by the robot's own model."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agora.deploy.calibrate_loop import mean_offset_m, simulate_path
from agora.robot_core.cells import UNMAPPED
from agora.robot_core.geometry import Pose
from agora.robot_core.local_map import LocalMap, MapGeometry, SensorReading
from agora.robot_core.loop_closing import (
    LandmarkView,
    adjust_path,
    corrected_pose,
    corrected_pose_from_views,
    noisy_relative_observation,
    redraw_local_maps,
    relative_pose,
    spread_exact,
    updated_submission,
)
from agora.robot_core.loop_params import parse_loop_params
from agora.robot_core.motion import default_robot_file, parse_robot_file
from agora.sim.floors import generate_open_floor
from agora.sim.footprint import footprint_reading

TEXT = default_robot_file().read_text(encoding="utf-8")
PARAMS = parse_robot_file(TEXT)
LOOP = parse_loop_params(TEXT)
SUPERVISOR_COV = np.eye(2) * 0.02 ** 2  # a supervisor whose own error is 1 cell^2


def close_on_supervisor(path, rng):
    """The explorer sees a supervisor 0.3 m ahead of its true end pose through the noisy sensor."""
    last = path.true[-1]
    supervisor_true = last.moved(forward_m=0.3)
    noise = np.linalg.cholesky(SUPERVISOR_COV) @ rng.standard_normal(2)
    supervisor = Pose(supervisor_true.x_m + noise[0], supervisor_true.y_m + noise[1], supervisor_true.theta_rad)
    seen = noisy_relative_observation(relative_pose(last, supervisor_true), LOOP.relative_cov_m2, rng)
    return corrected_pose(supervisor, SUPERVISOR_COV, seen, LOOP.relative_cov_m2,
                          heading_rad=path.estimated[-1].theta_rad)


# ------------------------------------------------------------ relative localisation


def test_a_noiseless_observation_of_a_supervisor_gives_the_true_pose():
    explorer = Pose(1.2, 3.4, 2.0)
    supervisor = Pose(1.5, 3.1, -0.7)
    seen = relative_pose(explorer, supervisor)
    pose, cov = corrected_pose(supervisor, np.zeros((2, 2)), seen, np.zeros((2, 2)))
    assert pose.as_tuple() == pytest.approx(explorer.as_tuple(), abs=1e-12)
    assert np.allclose(cov, 0.0)


def test_the_observation_covariance_turns_with_the_explorer():
    rel_cov = np.diag([4e-4, 1e-4])  # less certain along the line of sight
    sup_cov = np.eye(2) * 1e-5
    facing_y = Pose(0.0, 0.0, math.pi / 2)
    seen = relative_pose(facing_y, Pose(0.0, 0.3, math.pi / 2))
    assert (seen.x_m, seen.y_m) == pytest.approx((0.3, 0.0))
    _, cov = corrected_pose(Pose(0.0, 0.3, math.pi / 2), sup_cov, seen, rel_cov)
    # Seen along world y, so the observation's large variance lies along y.
    assert cov == pytest.approx(np.diag([1e-4 + 1e-5, 4e-4 + 1e-5]))


@pytest.mark.slow
def test_noisy_observations_have_the_thesis_covariance_and_repeat_with_the_seed():
    true = Pose(0.3, 0.05, 0.1)
    draws = [noisy_relative_observation(true, LOOP.relative_cov_m2, np.random.default_rng(7)) for _ in range(2)]
    assert draws[0] == draws[1]
    rng = np.random.default_rng(0)
    samples = np.array([[(o := noisy_relative_observation(true, LOOP.relative_cov_m2, rng)).x_m, o.y_m]
                        for _ in range(4000)])
    assert samples.mean(axis=0) == pytest.approx([0.3, 0.05], abs=2e-3)
    # 5.2.1: [[457.87, 112.83], [112.83, 536.48]] mm^2.
    assert np.cov(samples, rowvar=False) * 1e6 == pytest.approx(np.array([[457.874, 112.8287],
                                                                          [112.8287, 536.4766]]), rel=0.1, abs=15)


def test_one_view_corrects_exactly_as_a_single_observation():
    explorer, supervisor = Pose(1.2, 3.4, 2.0), Pose(1.5, 3.1, -0.7)
    seen = noisy_relative_observation(relative_pose(explorer, supervisor), LOOP.relative_cov_m2,
                                      np.random.default_rng(3))
    believed = Pose(1.25, 3.35, 2.01)
    one = corrected_pose(supervisor, SUPERVISOR_COV, seen, LOOP.relative_cov_m2, heading_rad=believed.theta_rad)
    views = corrected_pose_from_views(supervisor, SUPERVISOR_COV, [LandmarkView(seen, LOOP.relative_cov_m2, believed)],
                                      now=believed)
    assert views[0].as_tuple() == pytest.approx(one[0].as_tuple(), abs=1e-12)
    assert views[1] == pytest.approx(one[1], abs=1e-15)


@pytest.mark.slow
def test_five_views_cut_the_observation_error_but_not_the_supervisors():
    rng = np.random.default_rng(0)
    explorer, supervisor = Pose(2.0, 1.0, 0.3), Pose(2.35, 1.1, 1.0)
    truth = relative_pose(explorer, supervisor)
    errors = {1: [], 5: []}
    for _ in range(1500):
        seen = [noisy_relative_observation(truth, LOOP.relative_cov_m2, rng) for _ in range(5)]
        for n in errors:
            pose, cov = corrected_pose_from_views(supervisor, SUPERVISOR_COV,
                                                  [LandmarkView(s, LOOP.relative_cov_m2, explorer) for s in seen[:n]],
                                                  now=explorer)
            errors[n].append(math.hypot(pose.x_m - explorer.x_m, pose.y_m - explorer.y_m))
    # The views' noise averages out by about sqrt(5) (an exact supervisor here).
    assert np.mean(errors[5]) / np.mean(errors[1]) == pytest.approx(1 / math.sqrt(5), rel=0.1)
    # The covariance: the supervisor's once, the observations' divided among the views.
    _, cov = corrected_pose_from_views(supervisor, SUPERVISOR_COV,
                                       [LandmarkView(truth, LOOP.relative_cov_m2, explorer)] * 5, now=explorer)
    rot = np.array([[math.cos(0.3), -math.sin(0.3)], [math.sin(0.3), math.cos(0.3)]])
    assert cov == pytest.approx(SUPERVISOR_COV + rot @ LOOP.relative_cov_m2 @ rot.T / 5, rel=1e-9)


def test_a_view_taken_before_a_move_is_carried_along_by_dead_reckoning():
    supervisor = Pose(1.0, 1.0, 0.0)
    before, after = Pose(0.6, 1.0, 0.0), Pose(0.65, 1.02, 0.0)  # the truth and the estimate agree here
    early = LandmarkView(relative_pose(before, supervisor), np.zeros((2, 2)), before)
    late = LandmarkView(relative_pose(after, supervisor), np.zeros((2, 2)), after)
    pose, _ = corrected_pose_from_views(supervisor, np.zeros((2, 2)), [early, late], now=after)
    assert (pose.x_m, pose.y_m) == pytest.approx((0.65, 1.02), abs=1e-12)
    with pytest.raises(ValueError, match="at least one view"):
        corrected_pose_from_views(supervisor, np.zeros((2, 2)), [], now=after)


# ------------------------------------------------------------ adjusting a path


@pytest.mark.slow
def test_adjusted_paths_are_much_closer_to_the_truth_than_dead_reckoning():
    """5.2.3 / table 5.2: the thesis found 17.99 -> 9.65 cm (end known exactly).

    400 moves bring the error to about the collaboration emax of 20 cells^2 (5.3),
    when an explorer would close its loop.
    """
    rng = np.random.default_rng(11)
    dead, exact, adjusted = [], [], []
    for _ in range(40):
        path = simulate_path(PARAMS, moves=400, rng=rng)
        pose, cov = close_on_supervisor(path, rng)
        result = adjust_path(path.estimated, path.covs_m2, pose, cov, step_cov_m2=LOOP.step_cov_m2)
        dead.append(mean_offset_m(path.estimated, path.true))
        exact.append(mean_offset_m(spread_exact(path.estimated, path.true[-1]), path.true))
        adjusted.append(mean_offset_m(result.poses, path.true))
    assert np.mean(exact) < 0.7 * np.mean(dead)
    assert np.mean(adjusted) < 0.8 * np.mean(dead)
    assert np.mean(np.array(adjusted) < np.array(dead)) > 0.75  # most paths improve


def test_the_end_takes_the_correction_and_every_covariance_shrinks():
    rng = np.random.default_rng(3)
    path = simulate_path(PARAMS, moves=300, rng=rng)
    pose, cov = close_on_supervisor(path, rng)
    result = adjust_path(path.estimated, path.covs_m2, pose, cov, step_cov_m2=LOOP.step_cov_m2)
    assert (result.poses[-1].x_m, result.poses[-1].y_m) == (pose.x_m, pose.y_m)
    assert np.array_equal(result.covs_m2[-1], cov)
    errors = result.error_cells2()
    dead = [np.sqrt(np.linalg.det(c)) / 0.02 ** 2 for c in path.covs_m2]
    assert all(e < d for e, d in zip(errors[1:], dead[1:], strict=True))
    assert errors[-1] < 0.3 * dead[-1]
    # Headings stay the compass's.
    assert [p.theta_rad for p in result.poses] == [p.theta_rad for p in path.estimated]


def test_a_zero_correction_changes_nothing():
    path = simulate_path(PARAMS, moves=80, rng=np.random.default_rng(5))
    end = path.estimated[-1]
    result = adjust_path(path.estimated, path.covs_m2, end, path.covs_m2[-1] * 0.1, step_cov_m2=LOOP.step_cov_m2)
    for adjusted, estimate in zip(result.poses, path.estimated, strict=True):
        assert (adjusted.x_m, adjusted.y_m) == pytest.approx((estimate.x_m, estimate.y_m), abs=1e-12)
    assert np.allclose(result.shift_m, 0.0, atol=1e-12)


def test_the_correction_is_spread_linearly_in_path_index():
    poses = [Pose(0.1 * i, 0.0, 0.0) for i in range(5)]
    doubtful = [np.eye(2) * 1e6] * 5  # dead reckoning nearly worthless: the spread shows alone
    result = adjust_path(poses, doubtful, Pose(0.4, 0.2, 0.0), np.eye(2) * 1e-9, step_cov_m2=np.eye(2) * 1e-9)
    assert [s[1] for s in result.shift_m] == pytest.approx([0.0, 0.05, 0.1, 0.15, 0.2], abs=1e-6)
    assert [s[0] for s in result.shift_m] == pytest.approx([0.0] * 5, abs=1e-6)


def test_adjustment_is_deterministic_for_a_seed():
    def run():
        rng = np.random.default_rng(21)
        path = simulate_path(PARAMS, moves=60, rng=rng)
        pose, cov = close_on_supervisor(path, rng)
        return adjust_path(path.estimated, path.covs_m2, pose, cov, step_cov_m2=LOOP.step_cov_m2).poses
    assert run() == run()


@pytest.mark.parametrize(("covs", "end_cov", "match"), [
    ([np.eye(2)] * 2, np.eye(2), "covs_m2 has 2 entries for 3 poses"),
    ([np.eye(2)] * 3, np.array([[1.0, 0.0], [0.0, -1.0]]), "corrected_cov_m2 must be positive semi-definite"),
    ([np.eye(2), np.eye(3), np.eye(2)], np.eye(2), r"covs_m2\[1\] must be a finite 2x2"),
])
def test_bad_paths_are_refused_with_the_reason(covs, end_cov, match):
    poses = [Pose(0.0, 0.0, 0.0), Pose(0.1, 0.0, 0.0), Pose(0.2, 0.0, 0.0)]
    with pytest.raises(ValueError, match=match):
        adjust_path(poses, covs, Pose(0.2, 0.1, 0.0), end_cov, step_cov_m2=np.eye(2))


def test_the_robot_file_holds_both_covariances():
    assert LOOP.relative_cov_m2 * 1e6 == pytest.approx(np.array([[457.874, 112.8287], [112.8287, 536.4766]]))
    assert np.all(np.linalg.eigvalsh(LOOP.step_cov_m2) > 0)
    with pytest.raises(ValueError, match="calibrate-loop"):
        parse_loop_params(TEXT.split("[loop_closing]")[0])
    broken = TEXT.replace("step_cov_mm2 = [[", "step_cov_mm2 = [[-")
    with pytest.raises(ValueError, match="positive definite"):
        parse_loop_params(broken)


# ------------------------------------------------------------ redrawing local maps

GEO = MapGeometry()
EMAX = 20.0


def test_a_map_redrawn_with_exact_poses_equals_the_map_drawn_from_the_truth():
    floor = generate_open_floor(np.random.default_rng(2), size_cells=GEO.env_cells)
    rng = np.random.default_rng(4)
    path = simulate_path(PARAMS, moves=40, rng=rng, start=Pose(2.0, 2.0, 0.3))
    index = GEO.index_for(2.0, 2.0)
    drawn_wrong = LocalMap.empty(GEO, index)
    drawn_true = LocalMap.empty(GEO, index)
    for k, (estimate, true) in enumerate(zip(path.estimated, path.true, strict=True)):
        points, occupied = footprint_reading(floor, true, near_m=PARAMS.camera_near_m, far_m=PARAMS.camera_far_m,
                                             fov_rad=PARAMS.camera_fov_rad)
        for local, pose in ((drawn_wrong, estimate), (drawn_true, true)):
            local.integrate(SensorReading(scan_id=k, pose=pose, error_cells2=1.0 + 0.1 * k, points_robot_m=points,
                                          occupied=occupied), error_scale=EMAX)
    other = LocalMap.empty(GEO, (index[0] + 3, index[1]))
    before = drawn_wrong.grid.copy()
    assert not np.array_equal(before, drawn_true.grid)  # the dead-reckoning error shows in the map
    exact = {k: (true, 1.0 + 0.1 * k) for k, true in enumerate(path.true)}
    result = redraw_local_maps([drawn_wrong, other], exact, error_scale=EMAX)
    assert np.array_equal(result.maps[0].grid, drawn_true.grid)
    assert result.changed == [index]
    assert np.array_equal(result.maps[1].grid, np.full((84, 84), UNMAPPED, np.uint8))
    assert np.array_equal(drawn_wrong.grid, before)  # the input is left alone
    assert [r.pose for r in result.maps[0].readings] == path.true


def test_redraw_keeps_readings_that_were_not_adjusted_and_lowers_the_error():
    index = (2, 2)
    local = LocalMap.empty(GEO, index)
    points = np.array([[0.3, 0.0], [0.32, 0.02]], dtype=np.float32)
    for k in range(3):
        local.integrate(SensorReading(scan_id=k, pose=Pose(1.4 + 0.1 * k, 1.4, 0.0), error_cells2=10.0,
                                      points_robot_m=points, occupied=np.array([False, True])), error_scale=EMAX)
    result = redraw_local_maps([local], {2: (Pose(1.6, 1.45, 0.0), 2.0)}, error_scale=EMAX)
    readings = result.maps[0].readings
    assert [r.pose for r in readings[:2]] == [r.pose for r in local.readings[:2]]
    assert readings[2].pose == Pose(1.6, 1.45, 0.0) and readings[2].error_cells2 == 2.0
    assert result.maps[0].cell_value_at(1.6 + 0.3, 1.45) != local.cell_value_at(1.6 + 0.3, 1.45)
    with pytest.raises(ValueError, match="scan 1: error"):
        redraw_local_maps([local], {1: (Pose(1.5, 1.4, 0.0), float("nan"))}, error_scale=EMAX)


def test_what_is_for_sale_after_a_redraw_holds_only_the_robots_readings():
    index = (2, 2)
    base = np.full((84, 84), UNMAPPED, np.uint8)
    base[0:10, 0:10] = 130  # synced from the aggregator / carried over: not the robot's to resell
    local = LocalMap.from_base(GEO, index, base)
    local.integrate(SensorReading(scan_id=9, pose=Pose(1.4, 1.4, 0.0), error_cells2=10.0,
                                  points_robot_m=np.array([[0.3, 0.0]], np.float32), occupied=np.array([True])),
                    error_scale=EMAX)
    untouched = LocalMap.empty(GEO, (0, 0))
    result = redraw_local_maps([local, untouched], {9: (Pose(1.44, 1.4, 0.0), 1.0)}, error_scale=EMAX)
    assert [tuple(m.index) for m in result.for_sale] == [index]
    sale = result.for_sale[0]
    assert np.all(sale.grid[0:10, 0:10] == UNMAPPED) and np.all(result.maps[0].grid[0:10, 0:10] == 130)
    assert sale.cell_value_at(1.74, 1.4) == result.maps[0].cell_value_at(1.74, 1.4) != UNMAPPED
    assert np.count_nonzero(sale.grid != UNMAPPED) == 1
    offer = updated_submission(sale, rid="r1", seq=4, emax=EMAX)
    assert offer.updated and [s.scan_id for s in offer.scans] == [9] and offer.scans[0].pose.x_m == 1.44
