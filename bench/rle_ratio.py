"""Run-length compression of local maps (2.2.4): the thesis reports 7056 → ≈ 507
bytes on average (93 %). This measures the ratio on the local maps that a
simulated mission actually submits, next to an all-unmapped map (best case) and
uniform noise (worst case).

    .venv/bin/python bench/rle_ratio.py [--steps 300]
"""

from __future__ import annotations

import argparse
import asyncio
import tempfile
import time
from pathlib import Path

import numpy as np

from agora.deploy.mission import MissionConfig, run_mission
from agora.robot_core import rle
from agora.robot_core.cells import UNMAPPED
from agora.robot_core.local_map import MapGeometry


def measure(name: str, grids: list[np.ndarray]) -> tuple[str, int, float, float, float]:
    started = time.perf_counter()
    sizes = [len(rle.compress(g)) for g in grids]
    us = (time.perf_counter() - started) / len(grids) * 1e6
    mean = float(np.mean(sizes))
    return name, len(grids), mean, 1 - mean / grids[0].size, us


async def main(steps: int) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        result = await run_mission(MissionConfig(steps=steps, record=False, out=Path(tmp)))
    global_map = np.asarray(result.outcome.global_map)
    geometry = MapGeometry(env_cells=global_map.shape[0])
    n = geometry.maps_per_axis
    touched = [global_map[geometry.slice_of((i, j))] for i in range(n) for j in range(n)]
    touched = [g for g in touched if np.any(g != UNMAPPED)]
    rng = np.random.default_rng(0)
    rows = [
        measure("local maps with data (mission)", touched),
        measure("all unmapped", [np.full((84, 84), UNMAPPED, np.uint8)] * 50),
        measure("uniform noise (worst case)", [rng.integers(0, 256, (84, 84), dtype=np.uint8) for _ in range(50)]),
    ]
    print(f"{'local maps':<34} {'n':>5} {'mean bytes':>11} {'reduction':>10} {'us/map':>8}")
    for name, count, mean, ratio, us in rows:
        print(f"{name:<34} {count:>5} {mean:>11.1f} {ratio:>9.1%} {us:>8.1f}")
    print("thesis (2.2.4): 7056 -> 507.3 bytes, 93 % reduction")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=300)
    asyncio.run(main(parser.parse_args().steps))
