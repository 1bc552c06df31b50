"""calculate_profit (4.2.2, issue 28): µs per evaluated target and ms per request, the old evaluation path
beside the new one in the same process, and the CPU a robot-iteration of the default mission costs with each.

The requests are the recorded ones the same-answers test replays (bench/capture_fixture.py made them from
fixed-seed missions, so the local maps are realistic). Old is agora.robot_core._reference (the code before
issue 28's speed-ups), new is the code the robots run; each is timed three times, interleaved, and the
fastest pass kept, as CPU time (process_time) and wall time. The missions run once with each path, in this
process (the in-process worker included), and must end with the same map.

The thesis: about 10^2 µs per local-area target on a 2014 x86 machine, 10^5 µs on the robots' ARM.

    .venv/bin/python bench/profit_offload.py [--steps 100] [--no-missions] [--zero-workers]
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import tempfile
import time
import zlib
from pathlib import Path

import msgpack
from results_doc import patient_lockstep, warm_up, write_section

from agora.deploy.mission import MissionConfig, run_mission
from agora.robot_core._reference import accurate as reference_accurate
from agora.robot_core._reference.profit import local_area_profit, wide_area_profit
from agora.robot_core._reference.switch import reference_mode
from agora.robot_core.behaviours.local_area_exploration import LocalAreaExploration
from agora.robot_core.behaviours.wide_area_exploration import WideAreaExploration
from agora.robot_core.planning import accurate, ik_solver
from agora.schemas.codec import decode
from agora.schemas.compute import ProfitRequest

FIXTURE = Path(__file__).resolve().parent.parent / "tests" / "robot_core" / "data" / "profit_requests.msgpack.zlib"
PASSES = 3


def recorded_requests() -> list[ProfitRequest]:
    return [decode(blob, ProfitRequest) for blob in msgpack.unpackb(zlib.decompress(FIXTURE.read_bytes()))]


def fresh_memos() -> None:
    """Forget the view planner's memoised view centres (they persist over a mission, not over these passes)."""
    accurate._TABLES.clear()
    ik_solver.kinematics.cache_clear()
    reference_accurate._kinematics.cache_clear()
    reference_accurate._screen.cache_clear()


def time_requests(requests: list[ProfitRequest]) -> list[str]:
    rows = [f"{'behaviour':<23} {'reqs':>4} {'targets':>7} | {'CPU us/target':>13} {'':>6} | "
            f"{'CPU ms/request':>15} {'':>6} | {'wall ms/request':>15} {'':>6} | {'CPU':>5}",
            f"{'':<23} {'':>4} {'':>7} | {'old':>6} {'new':>6} {'':>6} | {'old':>7} {'new':>7} {'':>6} | "
            f"{'old':>7} {'new':>7} {'':>6} | {'x':>5}"]
    cases = (("LOCAL_AREA_EXPLORATION", local_area_profit, LocalAreaExploration().calculate_profit),
             ("WIDE_AREA_EXPLORATION", wide_area_profit, WideAreaExploration().calculate_profit))
    for name, old, new in cases:
        chosen = [r for r in requests if r.behaviour == name]
        cpu: dict[str, float] = {}
        wall: dict[str, float] = {}
        evaluated = 0
        for _ in range(PASSES):
            for label, fn in (("old", old), ("new", new)):
                fresh_memos()  # no pass profits from the one before
                fn(chosen[0])  # warm the caches a robot's first request fills
                started_cpu, started_wall = time.process_time(), time.perf_counter()
                evaluated = sum(fn(r).evaluated for r in chosen)
                cpu[label] = min(cpu.get(label, float("inf")), time.process_time() - started_cpu)
                wall[label] = min(wall.get(label, float("inf")), time.perf_counter() - started_wall)
        n, t = len(chosen), max(evaluated, 1)
        rows.append(f"{name:<23} {n:>4} {evaluated:>7} | {cpu['old'] / t * 1e6:>6.0f} {cpu['new'] / t * 1e6:>6.0f} "
                    f"{'':>6} | {cpu['old'] / n * 1e3:>7.2f} {cpu['new'] / n * 1e3:>7.2f} {'':>6} | "
                    f"{wall['old'] / n * 1e3:>7.2f} {wall['new'] / n * 1e3:>7.2f} {'':>6} | "
                    f"{cpu['old'] / max(cpu['new'], 1e-9):>5.1f}")
    rows.append("goals (issue 28): a local-area target <= 50 us, a wide-area request <= 1 ms")
    rows.append("thesis (4.2.5): ~10^2 us per local-area target on x86 (2014), ~10^5 us on the robots' ARM")
    return rows


@contextlib.contextmanager
def profit_cpu(totals: dict[str, float]):
    """Add the thread CPU time spent in the two profit-centric calculate_profit to ``totals``."""
    saved = [(cls, cls.calculate_profit) for cls in (LocalAreaExploration, WideAreaExploration)]

    def timed(method):  # noqa: ANN001, ANN202
        def wrapper(self, request):  # noqa: ANN001, ANN202
            started = time.thread_time()
            try:
                return method(self, request)
            finally:
                totals["profit"] = totals.get("profit", 0.0) + time.thread_time() - started
        return wrapper

    try:
        for cls, method in saved:
            cls.calculate_profit = timed(method)
        yield
    finally:
        for cls, method in saved:
            cls.calculate_profit = method


async def missions(steps: int, *, zero_workers: bool) -> list[str]:
    rows = [f"{'4 robots, ' + str(steps) + ' steps':<28} {'CPU ms/robot-iter':>17} {'profit CPU ms':>13} "
            f"{'wall s':>7} {'ticks':>5} {'ticks/s':>8} {'step ms':>8} {'offloaded':>9} {'same map':>8}"]
    variants = [("old path, 1 worker", True, 1), ("new path, 1 worker", False, 1)]
    if zero_workers:
        variants.append(("new path, 0 workers", False, 0))
    first_hash = None
    with tempfile.TemporaryDirectory() as tmp:
        await warm_up(Path(tmp) / "warm-up")
        for n, (name, old, workers) in enumerate(variants):
            totals: dict[str, float] = {}
            cfg = MissionConfig(robots=4, steps=steps, workers=workers, record=False, out=Path(tmp) / str(n))
            with reference_mode() if old else contextlib.nullcontext(), profit_cpu(totals), patient_lockstep():
                started = time.process_time()
                report = (await run_mission(cfg)).report
                cpu = time.process_time() - started
            iterations = max(report["iterations"] * cfg.robots, 1)
            first_hash = first_hash or report["map_sha256"]
            rows.append(f"{name:<28} {cpu / iterations * 1e3:>17.1f} "
                        f"{totals.get('profit', 0.0) / iterations * 1e3:>13.1f} "
                        f"{report['wall_s']:>7.1f} {report['iterations']:>5} {report['ticks_per_s']:>8.2f} "
                        f"{report['robot_step_ms_mean']:>8.2f} "
                        f"{report['profit_offloaded']:>9} {'yes' if report['map_sha256'] == first_hash else 'NO':>8}")
    rows.append("CPU ms/robot-iter: the whole process (robots, worker, aggregator, world, Zenoh) over robots x "
                "iterations; profit CPU: inside calculate_profit of the two exploration behaviours")
    rows.append("goal (issue 28): <= 5 ms CPU per robot-iteration (from ~55 ms)")
    return rows


async def main(steps: int, with_missions: bool, zero_workers: bool) -> None:
    rows = time_requests(recorded_requests())
    if with_missions:
        rows += [""] + await missions(steps, zero_workers=zero_workers)
    text = "\n".join(rows)
    print(text)
    write_section("profit_offload", "calculate_profit: old evaluation path beside the new (bench/profit_offload.py)",
                  text)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--no-missions", action="store_true", help="time the recorded requests only")
    parser.add_argument("--zero-workers", action="store_true", help="also run the new path with 0 workers")
    args = parser.parse_args()
    asyncio.run(main(args.steps, not args.no_missions, args.zero_workers))
