"""True motion in the simulator: Box–Muller noise, contact, compass (thesis Appendix C)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agora.robot_core.geometry import Pose
from agora.robot_core.motion import Move, MotionParams, default_robot_file, load_robot_file
from agora.sim.floors import Floor, generate_open_floor
from agora.sim.motion import box_muller, compass_reading, resolve_contact, sample_move

RADIUS_M = 0.06


@pytest.fixture(scope="module")
def params() -> MotionParams:
    return load_robot_file(default_robot_file())


def ascii_floor(art: str, *, cell_m: float) -> Floor:
    """'#' occupied, '.' free; the top line is the largest y."""
    rows = [line.strip() for line in art.strip().splitlines()]
    grid = np.array([[ch == "#" for ch in row] for row in rows], dtype=bool)
    return Floor(name="ascii", occupied=grid[::-1], cell_m=cell_m)


def test_box_muller_gives_standard_normals() -> None:
    z = box_muller(np.random.default_rng(1), 100_001)
    assert z.shape == (100_001,)
    assert abs(z.mean()) < 0.02
    assert z.var() == pytest.approx(1.0, abs=0.02)
    assert abs(np.corrcoef(z[:-1], z[1:])[0, 1]) < 0.02
    assert abs(np.mean(np.abs(z) > 1.96) - 0.05) < 0.005  # Gaussian tails, not just two moments


def test_box_muller_survives_a_zero_uniform() -> None:
    class ZeroUniforms:
        def random(self, n: int) -> np.ndarray:
            return np.zeros(n)

    assert np.all(np.isfinite(box_muller(ZeroUniforms(), 4)))  # type: ignore[arg-type]


def test_same_seed_gives_the_same_noisy_moves(params: MotionParams) -> None:
    def run(seed: int) -> list[Pose]:
        rng = np.random.default_rng(seed)
        pose = Pose(x_m=5.0, y_m=5.0, theta_rad=0.3)
        path = []
        for move in [Move.forward(200_000), Move.rotate(1), Move.forward(0), Move.rotate(-1)] * 5:
            pose = sample_move(params, pose, move, rng)
            path.append(pose)
        return path

    assert run(4) == run(4) == run(4)
    assert run(4) != run(5)


@pytest.mark.parametrize("move", [Move.forward(300_000), Move.forward(0), Move.rotate(1), Move.rotate(-1)])
def test_noisy_moves_match_the_calibration(params: MotionParams, move: Move) -> None:
    n = 5000
    rng = np.random.default_rng(2024)
    start = Pose(x_m=0.0, y_m=0.0, theta_rad=0.0)  # robot frame == world frame
    ends = np.array([sample_move(params, start, move, rng).as_tuple() for _ in range(n)])
    cal = params.calibration(move)
    cov = np.cov(ends[:, :2].T)
    sd_fwd, sd_lat = math.sqrt(cal.var_fwd_m2), math.sqrt(cal.var_lat_m2)
    assert ends[:, 0].mean() == pytest.approx(cal.delta_fwd_m, abs=4 * sd_fwd / math.sqrt(n))
    assert ends[:, 1].mean() == pytest.approx(cal.delta_lat_m, abs=4 * sd_lat / math.sqrt(n))
    assert ends[:, 2].mean() == pytest.approx(cal.delta_orient_rad, abs=4 * math.sqrt(cal.var_orient_rad2 / n))
    rel = 5 * math.sqrt(2 / n)  # 5 sigma of a sample variance
    assert cov[0, 0] == pytest.approx(cal.var_fwd_m2, rel=rel)
    assert cov[1, 1] == pytest.approx(cal.var_lat_m2, rel=rel)
    assert ends[:, 2].var() == pytest.approx(cal.var_orient_rad2, rel=rel)
    sd_covar = math.sqrt((cal.var_fwd_m2 * cal.var_lat_m2 + cal.covar_fwd_lat_m2**2) / n)
    assert cov[0, 1] == pytest.approx(cal.covar_fwd_lat_m2, abs=5 * sd_covar)


def test_forward_move_into_a_wall_stops_before_it() -> None:
    floor = ascii_floor(
        """
        ##########
        #........#
        #........#
        #.....#..#
        #.....#..#
        #.....#..#
        #.....#..#
        #........#
        #........#
        ##########
        """,
        cell_m=0.05,
    )
    start = Pose(x_m=0.125, y_m=0.25, theta_rad=0.0)  # wall face at x = 0.30
    end = start.moved(forward_m=0.22, dtheta_rad=0.01)
    stopped, contact = resolve_contact(floor, start, end, radius_m=RADIUS_M, others=[], other_radius_m=RADIUS_M)
    assert contact
    assert floor.is_free_disc(stopped.x_m, stopped.y_m, RADIUS_M)
    assert 0.30 - RADIUS_M - 0.5 * floor.cell_m <= stopped.x_m <= 0.30 - RADIUS_M
    assert stopped.y_m == pytest.approx(0.25)
    assert stopped.theta_rad == end.theta_rad
    # Along the wall there is nothing to hit.
    along = Pose(x_m=0.125, y_m=0.125, theta_rad=math.pi / 2).moved(forward_m=0.2)
    free_end, free_contact = resolve_contact(
        floor, Pose(x_m=0.125, y_m=0.125, theta_rad=math.pi / 2), along,
        radius_m=RADIUS_M, others=[], other_radius_m=RADIUS_M,
    )
    assert not free_contact and free_end == along


def test_forward_move_into_another_robot_stops_at_its_body() -> None:
    floor = generate_open_floor(np.random.default_rng(0), size_cells=100)
    start = Pose(x_m=0.5, y_m=1.0, theta_rad=0.0)
    end = start.moved(forward_m=0.2)
    other = (0.75, 1.0)
    stopped, contact = resolve_contact(floor, start, end, radius_m=RADIUS_M, others=[other], other_radius_m=RADIUS_M)
    assert contact
    gap_m = math.hypot(stopped.x_m - other[0], stopped.y_m - other[1])
    assert 2 * RADIUS_M <= gap_m <= 2 * RADIUS_M + 0.5 * floor.cell_m
    passing, passed_contact = resolve_contact(
        floor, start, end, radius_m=RADIUS_M, others=[(0.75, 1.2)], other_radius_m=RADIUS_M
    )
    assert not passed_contact and passing == end


def test_compass_is_noisy_around_the_true_heading() -> None:
    rng = np.random.default_rng(3)
    readings = np.array([compass_reading(3.1, rng, sigma_rad=0.02) for _ in range(4000)])
    assert np.all((readings > -math.pi) & (readings <= math.pi))  # wrapped
    error = np.angle(np.exp(1j * (readings - 3.1)))
    assert abs(error.mean()) < 0.002
    assert error.std() == pytest.approx(0.02, rel=0.1)
    assert np.any(readings < 0)  # 3.1 + noise crosses pi and wraps
