"""Planner report (4.2.4, figs. 4.12-4.13): estimated vs actual moves per local-area target.

For each planner, simulated one-robot missions on the same floors and seeds;
targets are valued with the accurate planner's estimate (the thesis's kinematics
module) and the planner under test drives the robot there, re-planning from its
dead reckoning after every move. Every LOCAL_AREA_EXPLORATION target the robot
reached contributes the estimated and the actual moves. The thesis: the accurate planner estimated 1.46
moves per target on average; hill climbing needed 5.13.

    .venv/bin/python bench/planner_report.py [--seeds 3] [--steps 300]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from deploy.experiments import run_missions
from deploy.mission import MissionConfig

PLANNERS = ("accurate", "hill_climbing", "simple")


def main(seeds: int, steps: int) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        # As in the thesis, every target is valued with the accurate planner's estimate;
        # the planner under test then drives the robot to it.
        configs = [MissionConfig(robots=1, steps=steps, seed=seed, planner=planner, estimate_planner="accurate",
                                 record=False, idle_limit=0,
                                 out=Path(tmp) / f"{planner}-{seed}") for planner in PLANNERS for seed in range(seeds)]
        records: dict[str, list[dict]] = {p: [] for p in PLANNERS}
        area: dict[str, list[float]] = {p: [] for p in PLANNERS}
        for i, report in run_missions(configs):
            planner = configs[i].planner
            area[planner].append(report["area_mapped"])
            for log in report["_robot_memories"].values():
                records[planner] += [r for r in log if r["outcome"] == "success"]
    print(f"{'planner':<14} {'targets':>8} {'estimated':>10} {'actual':>8} {'actual/est':>11} {'area':>7}")
    for planner in PLANNERS:
        reached = records[planner]
        est = float(np.mean([r["estimated_moves"] for r in reached])) if reached else float("nan")
        act = float(np.mean([r["actual_moves"] for r in reached])) if reached else float("nan")
        print(f"{planner:<14} {len(reached):>8} {est:>10.2f} {act:>8.2f} {act / est:>11.2f} {np.mean(area[planner]):>7.3f}")
    print("thesis (4.2.4): accurate estimate 1.46 moves per target; hill climbing actually needed 5.13")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--steps", type=int, default=300)
    args = parser.parse_args()
    main(args.seeds, args.steps)
