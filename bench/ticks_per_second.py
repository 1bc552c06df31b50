"""Ticks per second of simulated missions (the default run and variations), and CPU per robot-iteration.

Prints a table; the first row (the default `agora run`, without recording, on the evaluation path before
issue 28's speed-ups: agora.robot_core._reference) is the baseline the others are compared against, all run
in this process. CPU is the whole process's (robots, worker, aggregator, world, Zenoh) over robots ×
iterations.

    .venv/bin/python bench/ticks_per_second.py [--steps 300] [--only-default]
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import tempfile
import time
from pathlib import Path

from results_doc import patient_lockstep, warm_up, write_section

from agora.deploy.mission import MissionConfig, run_mission
from agora.robot_core._reference.switch import reference_mode

VARIANTS = [
    ("default, old evaluation path", {}, True),
    ("default (4 robots, 1 worker), no recording", {}, False),
    ("default, recording", {"record": True}, False),
    ("4 robots, 0 workers", {"workers": 0}, False),
    ("4 robots, 3 workers", {"workers": 3}, False),
    ("1 robot", {"robots": 1}, False),
    ("8 robots", {"robots": 8}, False),
]


async def main(steps: int, only_default: bool) -> None:
    rows = []
    variants = VARIANTS[:2] if only_default else VARIANTS
    with tempfile.TemporaryDirectory() as tmp:
        await warm_up(Path(tmp) / "warm-up")
        for i, (name, overrides, old) in enumerate(variants):
            settings = {"steps": steps, "record": False, "out": Path(tmp) / str(i), **overrides}
            cfg = MissionConfig(**settings)
            with reference_mode() if old else contextlib.nullcontext(), patient_lockstep():
                started = time.process_time()
                report = (await run_mission(cfg)).report
                cpu = time.process_time() - started
            rows.append((name, report["iterations"], report["wall_s"], report["ticks_per_s"],
                         report["robot_step_ms_mean"], report["area_mapped"],
                         cpu / max(report["iterations"] * cfg.robots, 1) * 1e3))
    base = rows[0][3]
    lines = [f"{'configuration':<44} {'ticks':>6} {'wall s':>7} {'ticks/s':>8} {'ratio':>6} {'step ms':>8} "
             f"{'CPU ms/robot-iter':>17} {'area':>6}"]
    for name, ticks, wall, rate, step_ms, area, cpu_ms in rows:
        lines.append(f"{name:<44} {ticks:>6} {wall:>7.1f} {rate:>8.1f} {rate / base:>6.2f} {step_ms:>8.2f} "
                     f"{cpu_ms:>17.1f} {area:>6.3f}")
    text = "\n".join(lines)
    print(text)
    write_section("ticks_per_second", "Ticks per second and CPU per robot-iteration (bench/ticks_per_second.py)",
                  text)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--only-default", action="store_true", help="the default mission on the old and new path")
    args = parser.parse_args()
    asyncio.run(main(args.steps, args.only_default))
