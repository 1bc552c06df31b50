"""Running many simulated missions: in parallel processes, with progress shown.

Each mission runs in its own process (its own embedded router, its own loop),
so missions never share a Zenoh session and the machine's cores are used.
"""

from __future__ import annotations

import asyncio
import multiprocessing
import os
import sys
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from agora.agents.runtime.signals import EXIT_INTERRUPTED, interruptible
from agora.deploy.mission import MissionConfig, run_mission


def _run_one(cfg: MissionConfig) -> dict[str, Any]:
    try:
        result = asyncio.run(interruptible(run_mission(cfg)))
    except KeyboardInterrupt:
        if multiprocessing.parent_process() is not None:
            # A pool worker hit by Ctrl-C (the terminal signals the whole process group): the mission's actors
            # and sessions are closed by now. Leave, rather than start the next mission queued for this worker.
            sys.stderr.flush()
            os._exit(EXIT_INTERRUPTED)
        raise
    report = dict(result.report)
    report["_robot_memories"] = result.robot_logs
    return report


def _run_or_report(cfg: MissionConfig) -> dict[str, Any]:
    """A mission's report, or ``{"error": ...}`` if it failed (a campaign goes on without it)."""
    try:
        return _run_one(cfg)
    except Exception as exc:  # noqa: BLE001 - any failure of one mission is reported, not fatal
        return {"error": f"{type(exc).__name__}: {exc}"}


def run_missions(configs: list[MissionConfig], *, processes: int = 2,
                 progress: Callable[[int, int, MissionConfig, dict[str, Any]], None] | None = None,
                 keep_going: bool = False) -> Iterator[tuple[int, dict[str, Any]]]:
    """Yield (index, report) as missions finish (not necessarily in order).

    keep_going: a mission that fails yields ``{"error": message}`` instead of raising.
    """
    run = _run_or_report if keep_going else _run_one
    if processes <= 1:
        for i, cfg in enumerate(configs):
            report = run(cfg)
            if progress:
                progress(i + 1, len(configs), cfg, report)
            yield i, report
        return
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=processes, mp_context=context) as pool:
        futures = {pool.submit(run, cfg): i for i, cfg in enumerate(configs)}
        workers = list(pool._processes.values())  # noqa: SLF001 - the executor keeps them private
        try:
            try:
                for done, future in enumerate(as_completed(futures), start=1):
                    i = futures[future]
                    report = future.result()
                    if progress:
                        progress(done, len(configs), configs[i], report)
                    yield i, report
            except BrokenProcessPool:
                # A worker stopped by Ctrl-C leaves (``_run_one``); if that is seen before this process's own
                # KeyboardInterrupt (the signal may land on another of its threads), it is the same interrupt.
                if any(worker.exitcode == EXIT_INTERRUPTED for worker in workers):
                    raise KeyboardInterrupt from None
                raise
        except BaseException:
            # Interrupted (or the caller stopped early): missions not started yet are dropped instead of run,
            # and running ones are stopped. Ctrl-C signalled the workers already (the terminal signals the
            # whole process group); ``kill`` on this process alone did not.
            for worker in workers:
                if worker.is_alive():
                    worker.terminate()
            pool.shutdown(wait=True, cancel_futures=True)
            raise


class Progress:
    """'[ 3/20] 12.4 s  robots=2 emax=40 seed=1  area 0.071' lines on stderr."""

    def __init__(self, label: Callable[[MissionConfig], str]) -> None:
        self.label = label
        self.started = time.perf_counter()

    def __call__(self, done: int, total: int, cfg: MissionConfig, report: dict[str, Any]) -> None:
        elapsed = time.perf_counter() - self.started
        eta = elapsed / done * (total - done)
        outcome = (f"FAILED: {report['error']}" if "error" in report
                   else f"area {report['area_mapped']:.3f}  moves {report['moves']}")
        print(f"[{done:3d}/{total}] {elapsed:6.1f} s (eta {eta:5.0f} s)  {self.label(cfg)}  {outcome}",
              file=sys.stderr, flush=True)
