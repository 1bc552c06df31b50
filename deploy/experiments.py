"""Running many simulated missions: in parallel processes, with progress shown.

Each mission runs in its own process (its own embedded router, its own loop),
so missions never share a Zenoh session and the machine's cores are used.
"""

from __future__ import annotations

import asyncio
import multiprocessing
import sys
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any

from deploy.mission import MissionConfig, run_mission


def _run_one(cfg: MissionConfig) -> dict[str, Any]:
    result = asyncio.run(run_mission(cfg))
    report = dict(result.report)
    report["_robot_memories"] = result.robot_logs
    return report


def run_missions(configs: list[MissionConfig], *, processes: int = 2,
                 progress: Callable[[int, int, MissionConfig, dict[str, Any]], None] | None = None
                 ) -> Iterator[tuple[int, dict[str, Any]]]:
    """Yield (index, report) as missions finish (not necessarily in order)."""
    if processes <= 1:
        for i, cfg in enumerate(configs):
            report = _run_one(cfg)
            if progress:
                progress(i + 1, len(configs), cfg, report)
            yield i, report
        return
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=processes, mp_context=context) as pool:
        futures = {pool.submit(_run_one, cfg): i for i, cfg in enumerate(configs)}
        for done, future in enumerate(as_completed(futures), start=1):
            i = futures[future]
            report = future.result()
            if progress:
                progress(done, len(configs), configs[i], report)
            yield i, report


class Progress:
    """'[ 3/20] 12.4 s  robots=2 emax=40 seed=1  area 0.071' lines on stderr."""

    def __init__(self, label: Callable[[MissionConfig], str]) -> None:
        self.label = label
        self.started = time.perf_counter()

    def __call__(self, done: int, total: int, cfg: MissionConfig, report: dict[str, Any]) -> None:
        elapsed = time.perf_counter() - self.started
        eta = elapsed / done * (total - done)
        print(f"[{done:3d}/{total}] {elapsed:6.1f} s (eta {eta:5.0f} s)  {self.label(cfg)}  "
              f"area {report['area_mapped']:.3f}  moves {report['moves']}", file=sys.stderr, flush=True)
