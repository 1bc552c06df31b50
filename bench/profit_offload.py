"""Offloading calculate_profit (4.2.2): µs per evaluated target, and the robot's loop time
with and without a worker.

The thesis: about 10^2 µs per local-area target on a 2014 x86 machine, 10^5 µs on
the robots' ARM. Requests are captured from a real mission so the local maps are
realistic.

    .venv/bin/python bench/profit_offload.py
"""

from __future__ import annotations

import asyncio
import tempfile
import time
from pathlib import Path

from captured_requests import captured_requests

from agora.deploy.mission import MissionConfig, run_mission
from agora.robot_core.behaviours import default_registry


async def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        captured = await captured_requests(MissionConfig(robots=2, steps=200, workers=0, record=False,
                                                            out=Path(tmp) / "a"))
        loops = {}
        for workers in (0, 1):
            report = (await run_mission(MissionConfig(robots=4, steps=150, workers=workers, record=False,
                                                      out=Path(tmp) / f"w{workers}"))).report
            loops[workers] = report
    registry = default_registry()
    print(f"{'behaviour':<26} {'requests':>8} {'targets':>8} {'ms/request':>11} {'us/target':>10}")
    for name in ("LOCAL_AREA_EXPLORATION", "WIDE_AREA_EXPLORATION"):
        requests = [r for r in captured if r.behaviour == name][:150]
        behaviour = registry.create(name)
        started = time.perf_counter()
        evaluated = sum(behaviour.calculate_profit(r).evaluated for r in requests)
        elapsed = time.perf_counter() - started
        print(f"{name:<26} {len(requests):>8} {evaluated:>8} {elapsed / max(len(requests), 1) * 1e3:>11.2f} "
              f"{elapsed / max(evaluated, 1) * 1e6:>10.0f}")
    print("thesis (4.2.5): ~10^2 us per local-area target on x86 (2014), ~10^5 us on the robots' ARM")
    print()
    print(f"{'4 robots, 150 steps':<26} {'robot step ms':>14} {'ticks/s':>8} {'offloaded':>10} {'local':>6}")
    for workers, report in loops.items():
        print(f"{f'{workers} workers':<26} {report['robot_step_ms_mean']:>14.2f} {report['ticks_per_s']:>8.1f} "
              f"{report['profit_offloaded']:>10} {report['profit_local']:>6}")
    print("(one process: the worker shares the robots' CPU, so offloading shows its cost here, "
          "not the speed-up a worker host gives a weak robot)")


if __name__ == "__main__":
    asyncio.run(main())
