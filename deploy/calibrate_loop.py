"""``agora calibrate-loop``: the accuracy of map adjustment, learnt from simulated paths (5.2.3).

The thesis trained its model of the map adjustment from experiment logs: it
took sequences of poses from a known start, assumed the offset at the end was
known exactly and spread uniformly over the moves (table 5.2: dead reckoning
17.99 cm, adjusted 9.65 cm on average), and computed the covariance of the
change of the adjustment error from each pose to the one before, in the frame
along the move (fig. 5.7). This does the same with simulated paths: the
simulator's calibrated motion noise (Appendix C) drives random rotations and
forward bursts, the robot dead-reckons them with its compass (2.2.3), and the
per-move adjustment errors give ``[loop_closing] step_cov_mm2``. It then checks
the result: paths closed on a supervisor seen through the noisy relative
sensor, adjusted with ``robot_core.loop_closing.adjust_path``.
"""

from __future__ import annotations

import math
import re
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from agora.deploy import cli_args
from agora.robot_core.estimation import dead_reckon
from agora.robot_core.geometry import CELL_M, Pose
from agora.robot_core.loop_closing import (
    VIEWS_PER_CLOSE,
    LandmarkView,
    adjust_path,
    corrected_pose_from_views,
    noisy_relative_observation,
    relative_pose,
    spread_exact,
    step_errors,
)
from agora.robot_core.loop_params import MM2_PER_M2, parse_relative_cov
from agora.robot_core.motion import MotionParams, Move, default_robot_file, parse_robot_file
from agora.sim.motion import compass_reading, sample_move

TABLE = re.compile(r"^\[loop_closing\].*?(?=^\[|\Z)", re.DOTALL | re.MULTILINE)
ORIGIN = Pose(0.0, 0.0, 0.0)
ROTATION_SHARE = 0.35
"""Share of rotation steps among the random moves (exploration mixes both)."""


@dataclass(frozen=True)
class SimulatedPath:
    """One path from a known start: the true poses and what dead reckoning believed."""

    true: list[Pose]
    estimated: list[Pose]
    covs_m2: list[np.ndarray]


def random_move(params: MotionParams, rng: np.random.Generator) -> Move:
    """A rotation step (either way) or a forward burst of uniform length."""
    if rng.random() < ROTATION_SHARE:
        return Move.rotate(1 if rng.random() < 0.5 else -1)
    return Move.forward(int(rng.integers(0, params.max_burst_us + 1)))


def simulate_path(params: MotionParams, *, moves: int, rng: np.random.Generator,
                  start: Pose = ORIGIN, start_cov_m2: np.ndarray | None = None) -> SimulatedPath:
    """``moves`` random moves on open ground: true motion with the calibrated noise, and the
    robot's dead reckoning with a noisy compass. Pose 0 is the known start."""
    cov = np.zeros((2, 2)) if start_cov_m2 is None else np.asarray(start_cov_m2, dtype=np.float64)
    true, estimate = start, start
    trues, estimates, covs = [true], [estimate], [cov]
    for _ in range(moves):
        move = random_move(params, rng)
        true = sample_move(params, true, move, rng)
        compass = compass_reading(true.theta_rad, rng, sigma_rad=params.compass_sigma_rad)
        estimate, cov = dead_reckon(estimate, cov, move, compass, params)
        trues.append(true)
        estimates.append(estimate)
        covs.append(cov)
    return SimulatedPath(true=trues, estimated=estimates, covs_m2=covs)


def mean_offset_m(poses: list[Pose], true: list[Pose]) -> float:
    """Mean distance between poses and the true ones, excluding the known start [m]."""
    return float(np.mean([math.hypot(p.x_m - t.x_m, p.y_m - t.y_m) for p, t in zip(poses[1:], true[1:], strict=True)]))


def learn_step_cov(paths: list[SimulatedPath]) -> tuple[np.ndarray, np.ndarray]:
    """Mean and covariance of the per-move adjustment errors of exactly spread paths [m, m²]."""
    errors = np.concatenate([step_errors(spread_exact(p.estimated, p.true[-1]), p.true) for p in paths])
    return errors.mean(axis=0), np.cov(errors, rowvar=False)


@dataclass(frozen=True)
class Evaluation:
    dead_reckoning_m: list[float]
    exact_spread_m: list[float]
    adjusted_m: list[float]
    end_error_m: list[float]


def noisy_views(true_relative: Pose, relative_cov_m2: np.ndarray, at: Pose, rng: np.random.Generator, *,
                views: int = VIEWS_PER_CLOSE) -> list[LandmarkView]:
    """What an explorer standing at ``at`` (its estimate) sees of a supervisor at ``true_relative``
    in ``views`` frames, as CLOSE_LOOP takes them: independent draws of the noisy relative sensor."""
    return [LandmarkView(noisy_relative_observation(true_relative, relative_cov_m2, rng), relative_cov_m2, at)
            for _ in range(views)]


def evaluate(paths: list[SimulatedPath], *, step_cov_m2: np.ndarray, relative_cov_m2: np.ndarray,
             supervisor_cov_m2: np.ndarray, rng: np.random.Generator,
             sight_m: tuple[float, float] = (0.3, 0.0)) -> Evaluation:
    """Close every path on a supervisor ``sight_m`` ahead of the explorer's true end pose,
    whose own estimate is off by noise with ``supervisor_cov_m2``, seen in ``VIEWS_PER_CLOSE``
    frames through the noisy relative sensor; report the mean true offsets per path."""
    dr, exact, adjusted, end = [], [], [], []
    sup_chol = np.linalg.cholesky(supervisor_cov_m2)
    for path in paths:
        last = path.true[-1]
        supervisor_true = last.moved(forward_m=sight_m[0], lateral_m=sight_m[1])
        noise = sup_chol @ rng.standard_normal(2)
        supervisor_estimate = Pose(supervisor_true.x_m + float(noise[0]), supervisor_true.y_m + float(noise[1]),
                                   supervisor_true.theta_rad)
        views = noisy_views(relative_pose(last, supervisor_true), relative_cov_m2, path.estimated[-1], rng)
        pose, cov = corrected_pose_from_views(supervisor_estimate, supervisor_cov_m2, views, now=path.estimated[-1])
        result = adjust_path(path.estimated, path.covs_m2, pose, cov, step_cov_m2=step_cov_m2)
        dr.append(mean_offset_m(path.estimated, path.true))
        exact.append(mean_offset_m(spread_exact(path.estimated, last), path.true))
        adjusted.append(mean_offset_m(result.poses, path.true))
        end.append(math.hypot(pose.x_m - last.x_m, pose.y_m - last.y_m))
    return Evaluation(dead_reckoning_m=dr, exact_spread_m=exact, adjusted_m=adjusted, end_error_m=end)


def _mm2(cov_m2: np.ndarray) -> list[list[float]]:
    return [[round(float(v) * MM2_PER_M2, 4) for v in row] for row in cov_m2]


def loop_closing_table(step_cov_m2: np.ndarray, *, source: str) -> str:
    return (
        "[loop_closing]\n"
        "# Map adjustment on closing a loop (5.2.3): covariance of the adjustment error\n"
        "# added per move back along the path from the corrected end, in the frame of the\n"
        "# heading during the move (x along it) [mm^2]. robot_core.loop_closing.adjust_path\n"
        "# uses it to weigh the adjusted against the dead-reckoned poses.\n"
        f"# Measured by `agora calibrate-loop` ({source}).\n"
        f"step_cov_mm2 = {_mm2(step_cov_m2)}\n"
    )


def with_loop_closing(robot_toml: str, table: str) -> str:
    """The robot file text with its ``[loop_closing]`` table replaced (or appended)."""
    if TABLE.search(robot_toml):
        return TABLE.sub(lambda _m: table + "\n", robot_toml, count=1).rstrip() + "\n"
    return robot_toml.rstrip() + "\n\n" + table


def _summary(name: str, values_m: list[float]) -> str:
    cm = np.array(values_m) * 100.0
    return f"{name:<34}{cm.mean():>10.2f}{cm.std():>10.2f}"


def main(argv: list[str] | None = None) -> int:
    parser = cli_args.parser(prog="agora calibrate-loop", description=cli_args.plain(__doc__))
    parser.add_argument("--paths", type=int, default=400, help="simulated paths")
    parser.add_argument("--moves", type=int, default=200,
                        help="moves per path (thesis: typically over 100; 200 bring the error to about 12 cells^2)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the simulated paths")
    parser.add_argument("--robot", type=Path, default=default_robot_file(), help="robot file")
    parser.add_argument("--supervisor-error", type=float, default=1.0,
                        help="error magnitude of the supervisor's own estimate [cells^2]")
    parser.add_argument("--write", action="store_true", help="store the result in the robot file's [loop_closing]")
    args = parser.parse_args(argv)
    if args.paths < 2 or args.moves < 2:
        raise ValueError("--paths and --moves must be at least 2")
    if not args.supervisor_error >= 0.0:
        raise ValueError("--supervisor-error must be >= 0")
    text = args.robot.read_text(encoding="utf-8")
    params = parse_robot_file(text, source=str(args.robot))
    relative_cov = parse_relative_cov(text)
    rng = np.random.default_rng(args.seed)
    paths: list[SimulatedPath] = []
    every = max(1, args.paths // 10)
    for k in range(args.paths):
        paths.append(simulate_path(params, moves=args.moves, rng=rng))
        if (k + 1) % every == 0 or k + 1 == args.paths:
            print(f"[{k + 1}/{args.paths}] paths simulated", file=sys.stderr, flush=True)
    # Learn on one half, check on the other, so the check is not judged on its training data.
    half = len(paths) // 2
    mean, step_cov = learn_step_cov(paths[:half])
    sigma_m = math.sqrt(args.supervisor_error) * CELL_M
    result = evaluate(paths[half:], step_cov_m2=step_cov, relative_cov_m2=relative_cov,
                      supervisor_cov_m2=np.eye(2) * sigma_m ** 2, rng=rng)
    cov_mm2 = _mm2(step_cov)
    print(f"step covariance [mm^2] from {half} paths x {args.moves} moves "
          f"(frame of the move's heading; mean {mean[0] * 1e3:+.3f}, {mean[1] * 1e3:+.3f} mm)")
    print(f"{'':<12}{'along':>12}{'across':>12}")
    print(f"{'along':<12}{cov_mm2[0][0]:>12.4f}{cov_mm2[0][1]:>12.4f}")
    print(f"{'across':<12}{cov_mm2[1][0]:>12.4f}{cov_mm2[1][1]:>12.4f}")
    print()
    print(f"mean true offset over {len(paths) - half} other paths   mean cm    std cm")
    print(_summary("dead reckoning", result.dead_reckoning_m))
    print(_summary("spread, end known exactly", result.exact_spread_m))
    print(_summary("adjusted (supervisor, fused)", result.adjusted_m))
    print(_summary("corrected end pose", result.end_error_m))
    print(f"{'thesis (table 5.2)':<34}{'17.99 -> 9.65':>20}")
    table = loop_closing_table(step_cov, source=f"{half} paths of {args.moves} moves, seed {args.seed}")
    if args.write:
        args.robot.write_text(with_loop_closing(text, table), encoding="utf-8")
        print(f"wrote [loop_closing] to {args.robot}", file=sys.stderr)
    else:
        print()
        print(table, end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
