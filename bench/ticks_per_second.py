"""Ticks per second of simulated missions (the default run and variations).

Prints a table; the first row (the default `agora run`, without recording) is
the baseline the others are compared against, all run in this process.

    .venv/bin/python bench/ticks_per_second.py [--steps 300]
"""

from __future__ import annotations

import argparse
import asyncio
import tempfile
from pathlib import Path

from agora.deploy.mission import MissionConfig, run_mission

VARIANTS = [
    ("default (4 robots, 1 worker), no recording", {}),
    ("default, recording", {"record": True}),
    ("4 robots, 0 workers", {"workers": 0}),
    ("4 robots, 3 workers", {"workers": 3}),
    ("1 robot", {"robots": 1}),
    ("8 robots", {"robots": 8}),
]


async def main(steps: int) -> None:
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for i, (name, overrides) in enumerate(VARIANTS):
            settings = {"steps": steps, "record": False, "out": Path(tmp) / str(i), **overrides}
            report = (await run_mission(MissionConfig(**settings))).report
            rows.append((name, report["iterations"], report["wall_s"], report["ticks_per_s"],
                         report["robot_step_ms_mean"], report["area_mapped"]))
    base = rows[0][3]
    print(f"{'configuration':<44} {'ticks':>6} {'wall s':>7} {'ticks/s':>8} {'ratio':>6} {'step ms':>8} {'area':>6}")
    for name, ticks, wall, rate, step_ms, area in rows:
        print(f"{name:<44} {ticks:>6} {wall:>7.1f} {rate:>8.1f} {rate / base:>6.2f} {step_ms:>8.2f} {area:>6.3f}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=300)
    asyncio.run(main(parser.parse_args().steps))
