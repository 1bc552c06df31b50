"""Backpressure (issue 26, point 7): honest robots' ticks/s with and without one flooding client.

Runs the same lockstep mission twice in this process: unflooded, then flooded by a
client in a process of its own that joins the mission's router and floods the Map
Aggregator's ``map/submit`` as fast as it can (a window of asks in flight, up to
``--rate`` per second): valid submissions for the first half of the mission's ticks,
then invalid ones (schema-valid refusals and garbage bytes) for the second half. The
flooder speaks as a client id of its own (``flood``); once robot requests travel on
keys carrying the robot id (KEYSPACE.md), it is budgeted as that client.
Each mission runs in a fresh process of its own (a second mission in one process would
start from the first one's heap: that is what once looked like the flood growing memory).
Prints, per run, the honest robots' ticks per wall second and per CPU second of the
mission process, the slowdown, the flooder's counts (sent, busy, accepted, refused,
malformed), the aggregator's busy replies, the journal's size, the mission process's
peak RSS, and the peak size of each of the aggregator's tables (read once a second
from its stats, as ``agora status`` does). Goal: flooded at most 20 % slower, and no
table growing with the flood beyond its bound or the data it accepted.

The flooder's valid submissions are accepted as real data: it speaks under a robot
id, and on an open mesh nothing tells its data from a robot's. On the secured mesh
(``agora secure init``) the ACL confines each session to its own robot's keys, so
such data could only come from a robot's own credentials.

    .venv/bin/python bench/flood.py [--robots 4 --steps 120 --rate 400]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import resource
import subprocess
import sys
import tempfile
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path


import numpy as np

from agora.agents.runtime.ports import free_loopback_endpoint

FLOOD_RID = "flood"
WINDOW = 32
"""Asks the flooder keeps in flight."""
ORPHAN_S = 120.0
"""The flooder gives up once no tick has come for this long (its mission ended without it)."""


@dataclass
class Run:
    label: str
    ticks: int
    wall_s: float
    cpu_s: float
    busy: int
    journal_bytes: int
    peak_rss_mb: float
    accepted: int
    flood: dict[str, int]
    tables: dict[str, int]
    """The aggregator's tables at their peak (entries; contribution_kb: bytes of accepted map history)."""

    @property
    def ticks_per_wall_s(self) -> float:
        return self.ticks / self.wall_s

    @property
    def ticks_per_cpu_s(self) -> float:
        return self.ticks / self.cpu_s


# ---------------------------------------------------------------- the flooding client (own process)


def _submissions(kind: str, seq: int):
    from agora.robot_core import rle
    from agora.robot_core.cells import UNMAPPED, encode_cells
    from agora.schemas.common import PoseData
    from agora.schemas.mapping import LocalMapSubmission, ScanRecord

    grid = np.full((84, 84), UNMAPPED, dtype=np.uint8)
    error = 1.0 if kind == "valid" else 1e6  # invalid: far above any emax (refused, changes nothing)
    grid[10:40, 10:40] = encode_cells(False, min(error, 40.0), error_scale=40.0)
    scan = ScanRecord(scan_id=seq, pose=PoseData(x_m=0.5, y_m=0.5, theta_rad=0.0), error_cells2=error)
    return LocalMapSubmission(rid=FLOOD_RID, seq=seq, index=(0, 0), cells_rle=rle.compress(grid), scans=[scan])


async def _ask_once(bus, submit_key: str, counts: Counter[str], *, seq: int, invalid: bool) -> None:
    """One flooding ask: a valid submission, or (invalid) one far above emax or no payload at all."""
    from agora.agents.runtime.bus import BusError, RemoteError
    from agora.schemas.mapping import SubmissionReceipt

    counts["sent"] += 1
    try:
        if invalid and seq % 2:
            await bus.ask(submit_key, None, expected=SubmissionReceipt, timeout_s=5.0)  # no payload: malformed
            return
        receipt = await bus.ask(submit_key, _submissions("invalid" if invalid else "valid", seq),
                                expected=SubmissionReceipt, timeout_s=5.0)
        counts[f"receipt {receipt.status}"] += 1
    except RemoteError as exc:
        counts[exc.error.code] += 1
    except BusError as exc:
        counts[type(exc).__name__] += 1


async def flood_client(endpoint: str, mission: str, *, steps: int, rate_per_s: float) -> None:
    """Flood map/submit until the mission's last tick; print the counts as one JSON line."""
    from agora.agents.runtime import keys
    from agora.agents.runtime.bus import Bus
    from agora.agents.runtime.zenoh_config import client_config
    from agora.schemas.common import ClockTick

    bus = Bus.open(client_config(endpoint), mission=mission, name="flooder")
    counts: Counter[str] = Counter()
    tick = 0
    finished = asyncio.Event()
    submit_key = keys.map_submit(FLOOD_RID)

    last_tick_s = time.monotonic()

    def on_tick(_key: str, msg: ClockTick) -> None:
        nonlocal tick, last_tick_s
        tick = max(tick, msg.tick)
        last_tick_s = time.monotonic()
        if msg.final or msg.tick >= steps:
            finished.set()

    def one(seq: int) -> asyncio.Future[None]:
        return asyncio.ensure_future(_ask_once(bus, submit_key, counts, seq=seq, invalid=tick > steps // 2))

    try:
        bus.subscribe(keys.CLOCK_TICK, on_tick, expected=ClockTick)
        print("ready", flush=True)
        while tick < 1:
            await asyncio.sleep(0.01)
        started = time.monotonic()
        pending: set[asyncio.Task[None]] = set()
        seq = 0
        while not finished.is_set():
            if time.monotonic() - last_tick_s > ORPHAN_S:  # the mission is gone: stop, do not flood a void
                counts["orphaned"] += 1
                break
            if len(pending) >= WINDOW:
                _, pending = await asyncio.wait(pending, return_when=asyncio.FIRST_COMPLETED)
                continue
            due_s = started + seq / rate_per_s - time.monotonic()
            if due_s > 0:
                await asyncio.sleep(due_s)
            pending.add(one(seq))
            seq += 1
        counts["seconds"] = round(time.monotonic() - started)
        if pending:
            await asyncio.wait(pending, timeout=10.0)
    finally:
        bus.close()
    print(json.dumps(dict(counts)), flush=True)


# ---------------------------------------------------------------- the missions (a process each)


async def _watch_tables(endpoint: str, mission: str, peaks: dict[str, float], stop: asyncio.Event) -> None:
    """Ask the aggregator for its stats (``agora status`` does the same) once a second; keep each table's peak."""
    import zenoh

    from agora.agents.runtime import keys
    from agora.agents.runtime.bus import Bus, BusError
    from agora.agents.runtime.zenoh_config import client_config
    from agora.schemas.common import Ack
    from agora.schemas.ops import ActorStats

    bus = None
    try:
        while bus is None and not stop.is_set():
            try:
                bus = Bus.open(client_config(endpoint), mission=mission, name="flood-bench-tables")
            except zenoh.ZError:  # the mission's router is not listening yet
                await asyncio.sleep(0.5)
        while bus is not None and not stop.is_set():
            try:
                stats = await bus.ask(keys.stats("map-aggregator", "map-aggregator"), Ack(), expected=ActorStats,
                                      timeout_s=5.0)
                for name, value in stats.figures.items():
                    if name.startswith("table_"):
                        peaks[name[len("table_"):]] = max(peaks.get(name[len("table_"):], 0.0), value)
            except BusError:
                pass  # not serving yet, or busy: the next sample counts
            try:
                await asyncio.wait_for(stop.wait(), 1.0)
            except TimeoutError:
                pass
    finally:
        if bus is not None:
            bus.close()


async def mission_run(args: argparse.Namespace, out: Path, *, flooded: bool) -> dict:
    """One mission in this (fresh) process, flooded or not; what :class:`Run` holds, as a dict."""
    from agora.deploy.mission import MissionConfig, run_mission

    cfg = MissionConfig(robots=args.robots, steps=args.steps, workers=1, seed=args.seed, record=False, out=out,
                        metrics_every=0)
    endpoint = free_loopback_endpoint()
    flooder = None
    if flooded:
        flooder = subprocess.Popen([sys.executable, __file__, "--client", endpoint, cfg.mission,
                                    "--steps", str(args.steps), "--rate", str(args.rate)],
                                   stdout=subprocess.PIPE, text=True)
    tables: dict[str, float] = {}
    stop = asyncio.Event()
    watcher = asyncio.get_running_loop().create_task(_watch_tables(endpoint, cfg.mission, tables, stop))
    cpu0 = time.process_time()
    try:
        result = await run_mission(cfg, endpoint=endpoint)
    finally:
        cpu_s = time.process_time() - cpu0
        stop.set()
        await watcher
        counts: dict[str, int] = {}
        if flooder is not None:
            try:
                lines = flooder.communicate(timeout=60)[0].strip().splitlines()
                counts = json.loads(lines[-1]) if lines and lines[-1].startswith("{") else {}
            except subprocess.TimeoutExpired:
                flooder.kill()
    summary = result.outcome.summary
    return dict(label="flooded" if flooded else "unflooded", ticks=result.report["iterations"],
                wall_s=sum(result.outcome.tick_seconds), cpu_s=cpu_s, busy=summary.busy,
                journal_bytes=(out / "aggregator.journal").stat().st_size,
                peak_rss_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                accepted=summary.accepted, flood=counts, tables={k: int(v) for k, v in sorted(tables.items())})


def run_once(args: argparse.Namespace, out: Path, *, flooded: bool) -> Run:
    """One mission in a process of its own, so that its peak memory is its own (a second mission in the
    same process would start from the first one's heap)."""
    argv = [sys.executable, __file__, "--mission-run", "flooded" if flooded else "unflooded", str(out),
            "--robots", str(args.robots), "--steps", str(args.steps), "--seed", str(args.seed),
            "--rate", str(args.rate)]
    proc = subprocess.run(argv, stdout=subprocess.PIPE, text=True, check=False)
    lines = proc.stdout.strip().splitlines()
    if proc.returncode != 0 or not lines or not lines[-1].startswith("{"):
        raise RuntimeError(f"the {'flooded' if flooded else 'unflooded'} mission failed (exit {proc.returncode})")
    return Run(**json.loads(lines[-1]))


async def measure(args: argparse.Namespace) -> tuple[Run, Run]:
    with tempfile.TemporaryDirectory() as tmp:
        loop = asyncio.get_running_loop()
        base = await loop.run_in_executor(None, lambda: run_once(args, Path(tmp) / "base", flooded=False))
        flooded = await loop.run_in_executor(None, lambda: run_once(args, Path(tmp) / "flood", flooded=True))
    return base, flooded


def table(base: Run, flooded: Run) -> list[str]:
    slow_wall = 1 - flooded.ticks_per_wall_s / base.ticks_per_wall_s
    slow_cpu = 1 - flooded.ticks_per_cpu_s / base.ticks_per_cpu_s
    rows = [f"{'run':<10} {'ticks':>6} {'ticks/s wall':>13} {'ticks/CPU s':>12} {'accepted':>9} {'busy':>6} "
            f"{'journal KB':>11} {'peak RSS MB':>12}"]
    for run in (base, flooded):
        rows.append(f"{run.label:<10} {run.ticks:>6} {run.ticks_per_wall_s:>13.2f} {run.ticks_per_cpu_s:>12.2f} "
                    f"{run.accepted:>9} {run.busy:>6} {run.journal_bytes / 1024:>11.1f} {run.peak_rss_mb:>12.1f}")
    rows.append(f"slowdown: {slow_wall:+.1%} wall, {slow_cpu:+.1%} CPU (goal: at most 20 % slower)")
    sent = flooded.flood.get("sent", 0)
    seconds = max(flooded.flood.get("seconds", 0), 1)
    detail = ", ".join(f"{k} {v}" for k, v in sorted(flooded.flood.items()) if k not in ("sent", "seconds"))
    rows.append(f"flooder: {sent} asks in {seconds} s ({sent / seconds:.0f}/s): {detail}")
    rows.append("each mission in a process of its own (the aggregator shares it with the router, the world, the "
                "worker and the robots: peak RSS is that process's)")
    names = sorted(set(base.tables) | set(flooded.tables))
    rows.append(f"{'aggregator table (peak)':<24} {'unflooded':>10} {'flooded':>10}")
    for name in names:
        rows.append(f"{name:<24} {base.tables.get(name, 0):>10} {flooded.tables.get(name, 0):>10}")
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", type=int, default=4)
    parser.add_argument("--steps", type=int, default=120)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--rate", type=float, default=400.0, help="flooder's asks per second at most")
    parser.add_argument("--client", nargs=2, metavar=("ENDPOINT", "MISSION"), help=argparse.SUPPRESS)
    parser.add_argument("--mission-run", nargs=2, metavar=("LABEL", "OUT"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.client:
        asyncio.run(flood_client(*args.client, steps=args.steps, rate_per_s=args.rate))
        return
    if args.mission_run:
        label, out = args.mission_run
        print(json.dumps(asyncio.run(mission_run(args, Path(out), flooded=label == "flooded"))), flush=True)
        return
    base, flooded = asyncio.run(measure(args))
    print(f"{args.robots} robots, {args.steps} steps, seed {args.seed}; flood of map/submit up to "
          f"{args.rate:g}/s, {WINDOW} in flight: valid for ticks 1-{args.steps // 2}, then invalid")
    print("\n".join(table(base, flooded)))


if __name__ == "__main__":
    main()
