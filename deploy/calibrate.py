"""``agora calibrate``: exploration statistics from simulated missions (4.2.5, figs. 4.14–4.18).

The thesis estimated, from its experiment logs, how many moves a local-area
target takes and how much it maps as a local map fills up, and compiled those
numbers into the robot code. This runs simulated missions, collects every
LOCAL_AREA_EXPLORATION target the robots reached (the local map's mapped
fraction at adoption, the moves it took, the cells it mapped), bins them by
mapped fraction and writes the ``[exploration_statistics]`` table of a robot file.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path
from typing import Any

import numpy as np

from agora.deploy import cli_args
from agora.deploy.experiments import Progress, run_missions
from agora.deploy.mission import MissionConfig
from agora.robot_core.motion import default_robot_file

BINS = [round(0.1 * k, 1) for k in range(10)]
TABLE = re.compile(r"^\[exploration_statistics\].*?(?=^\[|\Z)", re.S | re.M)


def bin_targets(records: list[dict[str, Any]], *, min_samples: int = 5) -> tuple[list[float], list[float], list[int]]:
    """Mean cells gained and moves per target in each mapped-fraction bin (gaps filled from neighbours)."""
    cells: list[float | None] = []
    moves: list[float | None] = []
    counts = []
    for k, lo in enumerate(BINS):
        hi = BINS[k + 1] if k + 1 < len(BINS) else 1.01
        inside = [r for r in records if lo <= r["local_map_mapped"] < hi]
        counts.append(len(inside))
        if len(inside) >= min_samples:
            cells.append(float(np.mean([r["cells_gained"] for r in inside])))
            moves.append(float(np.mean([max(r["actual_moves"], 1) for r in inside])))
        else:
            cells.append(None)
            moves.append(None)
    return _fill(cells), _fill(moves), counts


def _fill(values: list[float | None]) -> list[float]:
    known = [(i, v) for i, v in enumerate(values) if v is not None]
    if not known:
        raise ValueError("no local-area targets were recorded; run longer missions")
    xs, ys = zip(*known, strict=True)
    return [round(float(np.interp(i, xs, ys)), 2) for i in range(len(values))]


def statistics_table(cells: list[float], moves: list[float], counts: list[int], *, threshold: float,
                     source: str) -> str:
    return (
        "[exploration_statistics]\n"
        "# How local-area exploration goes as a local map fills up (figs. 4.14-4.18):\n"
        "# for a local map whose mapped fraction is in bin k, the cells one\n"
        "# LOCAL_AREA_EXPLORATION target maps and the moves it takes. WIDE_AREA_EXPLORATION\n"
        "# uses them to estimate what an area will earn (fig. 4.16).\n"
        f"# Measured by `agora calibrate` ({source}); targets per bin: {counts}\n"
        f"mapped_fraction_bins = {BINS}\n"
        f"cells_per_target = {cells}\n"
        f"moves_per_target = {moves}\n"
        f"explored_threshold = {threshold}   # a local map counts as explored above this mapped fraction\n"
    )


def with_statistics(robot_toml: str, table: str) -> str:
    """The robot file text with its statistics table replaced (or appended)."""
    if TABLE.search(robot_toml):
        return TABLE.sub(table + "\n", robot_toml, count=1).rstrip() + "\n"
    return robot_toml.rstrip() + "\n\n" + table


def main(argv: list[str] | None = None) -> int:
    parser = cli_args.parser(prog="agora calibrate", description=cli_args.plain(__doc__))
    parser.add_argument("--robots", type=cli_args.integer(lo=1), default=2, help="robots per mission")
    parser.add_argument("--seeds", type=cli_args.integer(lo=1), default=4, help="missions: seeds 0..N-1")
    parser.add_argument("--steps", type=cli_args.integer(lo=1), default=400, help="iterations per mission")
    parser.add_argument("--floor", default="office", help="floor, as agora run --floor")
    parser.add_argument("--robot-file", type=Path, default=default_robot_file(), help="the robot file to calibrate")
    parser.add_argument("--threshold", type=cli_args.number(), default=0.6, help="explored_threshold to write")
    parser.add_argument("--out", type=Path, help="robot file to write (default: print the table)")
    parser.add_argument("--processes", type=cli_args.integer(lo=1), default=2, help="missions at once")
    args = parser.parse_args(argv)
    configs = [MissionConfig(robots=args.robots, steps=args.steps, seed=seed, floor=args.floor, record=False,
                             robot_file=args.robot_file, out=Path("runs/calibrate") / f"seed{seed}",
                             behaviours=("LOCAL_AREA_EXPLORATION", "AVOID_COLLISION"), idle_limit=0)
               for seed in range(args.seeds)]
    records: list[dict[str, Any]] = []
    progress = Progress(lambda cfg: f"seed={cfg.seed}")
    for _, report in run_missions(configs, processes=args.processes, progress=progress):
        for log in report["_robot_memories"].values():
            records += [r for r in log if r["outcome"] == "success" and r["cells_gained"] is not None]
    cells, moves, counts = bin_targets(records)
    table = statistics_table(cells, moves, counts, threshold=args.threshold,
                             source=f"{args.seeds} missions, {args.robots} robots, {args.steps} steps, "
                                    f"floor {args.floor}")
    if args.out is None:
        print(table)
    else:
        args.out.write_text(with_statistics(args.robot_file.read_text(encoding="utf-8"), table), encoding="utf-8")
        print(f"wrote {args.out} ({len(records)} targets)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
