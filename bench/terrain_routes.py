"""Routes over terrain against routes over local maps: what WIDE_AREA_EXPLORATION's calculate_profit costs.

Requests are captured from a real mission (8 robots deployed together on the larger office, routes over
terrain), then each is valued twice in this process: as captured, and with the terrain left out (routes over
local maps, the default). Also the aggregator's cost of drawing the terrain and unseen cells from its map.

    .venv/bin/python bench/terrain_routes.py
"""

from __future__ import annotations

import asyncio
import dataclasses
import tempfile
import time
from pathlib import Path

import numpy as np

from captured_requests import captured_requests

from agora.deploy.mission import MissionConfig
from agora.robot_core.behaviours import default_registry
from agora.robot_core.cells import UNMAPPED, encode_cells
from agora.robot_core.planning.terrain import known_free_terrain, unseen_terrain

BEHAVIOURS = ("WIDE_AREA_EXPLORATION", "SUPERVISION")


def _time(behaviour, requests: list) -> tuple[float, list]:  # noqa: ANN001 - a registry behaviour
    started = time.perf_counter()
    replies = [behaviour.calculate_profit(r) for r in requests]
    return (time.perf_counter() - started) / max(len(requests), 1), replies


async def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        captured = await captured_requests(MissionConfig(
            robots=8, steps=300, workers=0, record=False, floor="office-large", start="together", emax=20.0,
            mode="collaboration", routes="terrain", out=Path(tmp) / "a"))
    registry = default_registry()
    print(f"{'behaviour':<24} {'requests':>8} {'local maps ms':>14} {'terrain ms':>11} {'ratio':>6} "
          f"{'same target':>12}")
    for name in BEHAVIOURS:
        requests = [r for r in captured if r.behaviour == name and r.wide_terrain is not None][:200]
        behaviour = registry.create(name)
        plain = [dataclasses.replace(r, wide_terrain=None, wide_unseen=None) for r in requests]
        local_s, local_replies = _time(behaviour, plain)
        terrain_s, terrain_replies = _time(behaviour, requests)
        same = sum(a.target == b.target for a, b in zip(local_replies, terrain_replies, strict=True))
        print(f"{name:<24} {len(requests):>8} {local_s * 1e3:>14.2f} {terrain_s * 1e3:>11.2f} "
              f"{terrain_s / max(local_s, 1e-9):>6.2f} {same:>8}/{len(requests)}")
    grid = np.full((728, 728), UNMAPPED, dtype=np.uint8)
    grid[::2] = encode_cells(False, 0.0, error_scale=40.0)
    runs = 50
    started = time.perf_counter()
    for _ in range(runs):
        known_free_terrain(grid)
        unseen_terrain(grid)
    each_ms = (time.perf_counter() - started) / runs * 1e3
    print(f"\naggregator: terrain and unseen cells of a 728² map {each_ms:.2f} ms "
          "(drawn once per change of the committed map)")


if __name__ == "__main__":
    asyncio.run(main())
