"""Planner report (4.2.4, figs. 4.12-4.13): estimated vs actual moves per local-area target.

For each planner, simulated one-robot missions on the same floors and seeds;
targets are valued with the accurate planner's estimate (the thesis's kinematics
module) and the planner under test drives the robot there, re-planning from its
dead reckoning after every move. Every LOCAL_AREA_EXPLORATION target the robot
reached contributes the estimated and the actual moves; "moves/reached" counts
every move spent on local-area targets, the abandoned ones too, per target
reached. A stuck hill climber backs away and comes round again, as the thesis
describes, until the target's iteration limit. The thesis: the accurate planner
estimated 1.46 moves per target on average; hill climbing needed 5.13.

The view leeway (how close the view centre must come to the target) decides
how much the accurate planner's exact forward distances matter: the report
runs each leeway given.

    .venv/bin/python bench/planner_report.py [--seeds 3] [--steps 300] [--leeway 0.15 0.07]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from agora.deploy.experiments import run_missions
from agora.deploy.mission import MissionConfig

PLANNERS = ("accurate", "hill_climbing", "simple")


def report(seeds: int, steps: int, leeway_m: float) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        # As in the thesis, every target is valued with the accurate planner's estimate;
        # the planner under test then drives the robot to it.
        configs = [MissionConfig(robots=1, steps=steps, seed=seed, planner=planner, estimate_planner="accurate",
                                 record=False, idle_limit=0, view_leeway_m=leeway_m,
                                 out=Path(tmp) / f"{planner}-{seed}") for planner in PLANNERS for seed in range(seeds)]
        logs: dict[str, list[dict]] = {p: [] for p in PLANNERS}
        area: dict[str, list[float]] = {p: [] for p in PLANNERS}
        for i, mission in run_missions(configs):
            planner = configs[i].planner
            area[planner].append(mission["area_mapped"])
            for log in mission["_robot_memories"].values():
                logs[planner] += log
    print(f"\nview leeway {leeway_m:.2f} m, {seeds} seeds x {steps} steps, 1 robot")
    print(f"{'planner':<14} {'reached':>8} {'abandoned':>10} {'estimated':>10} {'actual':>8} {'actual/est':>11} "
          f"{'moves/reached':>14} {'area':>7}")
    for planner in PLANNERS:
        reached = [r for r in logs[planner] if r["outcome"] == "success"]
        abandoned = len(logs[planner]) - len(reached)
        nan = float("nan")
        est = float(np.mean([r["estimated_moves"] for r in reached])) if reached else nan
        act = float(np.mean([r["actual_moves"] for r in reached])) if reached else nan
        per_reached = sum(r["actual_moves"] for r in logs[planner]) / len(reached) if reached else nan
        print(f"{planner:<14} {len(reached):>8} {abandoned:>10} {est:>10.2f} {act:>8.2f} {act / est:>11.2f} "
              f"{per_reached:>14.2f} {np.mean(area[planner]):>7.3f}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--leeway", type=float, nargs="+", default=[0.15, 0.07], help="view leeways [m] to run")
    args = parser.parse_args()
    for leeway in args.leeway:
        report(args.seeds, args.steps, leeway)
    print("\nthesis (4.2.4): accurate estimate 1.46 moves per target; hill climbing actually needed 5.13")
