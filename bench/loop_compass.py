"""How much a loop close takes off a path's error, with our compass and with the thesis's (5.2.3, table 5.2).

For each compass and path length, simulates paths from a known start as
``agora calibrate-loop`` does (calibrated motion noise, dead reckoning with the
compass), learns the adjustment's step covariance on one half and closes the
other half's loops: once with the end offset known exactly (the thesis's
assumption for table 5.2), once on a supervisor seen through the noisy relative
sensor in five views and fused. Ratios are against dead reckoning on the same
paths; the thesis has 17.99 -> 9.65 cm (0.54).

    .venv/bin/python bench/loop_compass.py [--paths 400] [--seed 0] [--thesis-compass 0.072]
"""

from __future__ import annotations

import argparse
import dataclasses
import math

import numpy as np

from agora.deploy.calibrate_loop import evaluate, learn_step_cov, simulate_path
from agora.robot_core.geometry import CELL_M
from agora.robot_core.loop_params import parse_relative_cov
from agora.robot_core.motion import default_robot_file, parse_robot_file

MOVES = (100, 200, 400)
SUPERVISOR_ERROR_CELLS2 = 1.0


def _ratio(value: float, baseline: float) -> float:
    return value / baseline if baseline > 0 else math.inf


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--paths", type=int, default=400)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--thesis-compass", type=float, default=0.072,
                        help="the thesis's compass noise [rad] (Appendix A: about 4.1 deg)")
    args = parser.parse_args()
    text = default_robot_file().read_text(encoding="utf-8")
    ours = parse_robot_file(text)
    relative_cov = parse_relative_cov(text)
    supervisor_cov = np.eye(2) * SUPERVISOR_ERROR_CELLS2 * CELL_M ** 2
    compasses = {f"ours {ours.compass_sigma_rad:g} rad": ours,
                 f"thesis {args.thesis_compass:g} rad": dataclasses.replace(ours,
                                                                           compass_sigma_rad=args.thesis_compass)}
    print(f"{args.paths} paths per row (learn on half, close the other half), seed {args.seed}, "
          f"supervisor error {SUPERVISOR_ERROR_CELLS2:g} cells²; mean true offset along the path [cm]")
    print(f"{'compass':18s} {'moves':>5s} {'dead reckoning':>15s} {'end exact':>10s} {'ratio':>6s} "
          f"{'on supervisor':>14s} {'ratio':>6s} {'end pose':>9s}")
    for name, params in compasses.items():
        for moves in MOVES:
            rng = np.random.default_rng(args.seed)
            paths = [simulate_path(params, moves=moves, rng=rng) for _ in range(args.paths)]
            half = len(paths) // 2
            _, step_cov = learn_step_cov(paths[:half])
            result = evaluate(paths[half:], step_cov_m2=step_cov, relative_cov_m2=relative_cov,
                              supervisor_cov_m2=supervisor_cov, rng=rng)
            dr, exact, adjusted, end = (100.0 * float(np.mean(v)) for v in (
                result.dead_reckoning_m, result.exact_spread_m, result.adjusted_m, result.end_error_m))
            print(f"{name:18s} {moves:5d} {dr:15.2f} {exact:10.2f} {_ratio(exact, dr):6.2f} "
                  f"{adjusted:14.2f} {_ratio(adjusted, dr):6.2f} {end:9.2f}")


if __name__ == "__main__":
    main()
