"""How well a robot's dead-reckoned covariance (2.2.3, eq. 2.5) matches the error it really has.

Drives many simulated paths with the simulator's calibrated motion noise (fig. B.2,
``sim.motion.sample_move``) and a noisy compass, dead-reckons them with the robot's
own model (``robot_core.estimation.dead_reckon``), and compares, after n moves, the
error magnitude (3.2.2) of the covariance the robot believes with that of the spread
of its true errors. A ratio above 1 means the robot thinks itself worse than it is
(it reaches emax early); below 1, better.

    .venv/bin/python bench/dead_reckoning.py [--paths 300] [--moves 200] [--seed 0]
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable

import numpy as np

from agora.deploy.calibrate_loop import random_move
from agora.robot_core.estimation import dead_reckon
from agora.robot_core.geometry import Pose, error_magnitude_cells2
from agora.robot_core.motion import MotionParams, Move, default_robot_file, parse_robot_file
from agora.sim.motion import compass_reading, sample_move

Pattern = Callable[[int, np.random.Generator], Move]


def patterns(params: MotionParams) -> dict[str, Pattern]:
    longest = Move.forward(params.max_burst_us)
    return {
        "longest forward bursts": lambda i, rng: longest,
        "forward, rotation, alternating": lambda i, rng: longest if i % 2 else Move.rotate(1 if i % 4 == 1 else -1),
        "rotations only": lambda i, rng: Move.rotate(1),
        "random mix (calibrate-loop)": lambda i, rng: random_move(params, rng),
    }


def compare(params: MotionParams, pattern: Pattern, *, paths: int, moves: int,
            rng: np.random.Generator) -> tuple[float, float, float]:
    """(believed error, true-spread error [cells²], mean true offset [cm]) after ``moves`` moves."""
    offsets, believed = [], []
    for _ in range(paths):
        true = estimate = Pose(0.0, 0.0, 0.0)
        cov = np.zeros((2, 2))
        for i in range(moves):
            move = pattern(i, rng)
            true = sample_move(params, true, move, rng)
            compass = compass_reading(true.theta_rad, rng, sigma_rad=params.compass_sigma_rad)
            estimate, cov = dead_reckon(estimate, cov, move, compass, params)
        offsets.append((estimate.x_m - true.x_m, estimate.y_m - true.y_m))
        believed.append(cov)
    offsets_m = np.array(offsets)
    spread = error_magnitude_cells2(np.cov(offsets_m, rowvar=False))
    return (error_magnitude_cells2(np.mean(believed, axis=0)), spread,
            100.0 * float(np.mean(np.hypot(offsets_m[:, 0], offsets_m[:, 1]))))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--paths", type=int, default=300)
    parser.add_argument("--moves", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    params = parse_robot_file(default_robot_file().read_text(encoding="utf-8"))
    rng = np.random.default_rng(args.seed)
    print(f"{args.paths} paths of {args.moves} moves, seed {args.seed}, compass sigma {params.compass_sigma_rad} rad")
    print(f"{'moves':32s} {'believed [c²]':>14s} {'true spread [c²]':>17s} {'ratio':>6s} {'true offset [cm]':>17s}")
    for name, pattern in patterns(params).items():
        believed, spread, offset = compare(params, pattern, paths=args.paths, moves=args.moves, rng=rng)
        ratio = believed / spread if spread > 0 else math.inf
        print(f"{name:32s} {believed:14.2f} {spread:17.2f} {ratio:6.2f} {offset:17.2f}")


if __name__ == "__main__":
    main()
