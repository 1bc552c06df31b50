"""``agora run``: progress while the mission runs, a summary table at the end."""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import sys
import time

from typing import TYPE_CHECKING

from agora.agents.runtime.signals import interruptible, until_stop_signal
from agora.deploy.mission_config import MissionConfig

if TYPE_CHECKING:
    from agora.deploy.mission import MissionResult

EXIT_STALLED = 3
"""Exit code of a mission that could not go on (a service gone or silent; every robot gone)."""


def config_from_args(args: argparse.Namespace) -> MissionConfig:
    """The mission the flags and ``--config`` file ask for; ConfigError (a ValueError) naming a bad field."""
    overrides = {name: getattr(args, name) for name in
                 ("robots", "mode", "floor", "seed", "steps", "workers", "emax", "out", "live", "record",
                  "sensor", "obstacle_model", "vision_training_frames", "robot_model", "routes",
                  "explorers")}
    if args.config is not None:
        return MissionConfig.from_toml(args.config, **overrides)
    return MissionConfig(**{k: v for k, v in overrides.items() if v is not None})


class ProgressLine:
    """One line per metrics sample on stderr: tick, share done, area, error, rate."""

    def __init__(self, steps: int, *, enabled: bool) -> None:
        self.steps = steps
        self.enabled = enabled
        self.started = time.perf_counter()

    def __call__(self, tick: int, metrics: dict[str, float]) -> None:
        if not self.enabled:
            return
        elapsed = time.perf_counter() - self.started
        done = min(tick / self.steps, 1.0)
        bar = "#" * int(20 * done) + "." * (20 - int(20 * done))
        print(f"[{bar}] tick {tick:4d}/{self.steps}  area {metrics['area_mapped']:.3f}  "
              f"map error {metrics['avg_map_error']:5.2f}  {tick / max(elapsed, 1e-9):5.1f} ticks/s",
              file=sys.stderr, flush=True)


SUMMARY_ROWS = [
    ("robots", lambda res, r: f"{res.config.robots}"),
    ("iterations", lambda res, r: f"{r['iterations']}"),
    ("area mapped (fraction of floor)", lambda res, r: f"{r['area_mapped']:.4f}"),
    ("avg map error [cells^2]", lambda res, r: f"{r['avg_map_error']:.2f}"),
    ("avg position error [cells]", lambda res, r: f"{r['avg_position_error_cells']:.2f}"),
    ("occupancy agreement", lambda res, r: f"{r['occupancy_agreement']:.4f}"),
    ("moves", lambda res, r: f"{r['moves']}"),
    ("local maps submitted (refused)", lambda res, r: f"{r['local_maps_submitted']} ({r['local_maps_refused']})"),
    ("revenue (all robots)", lambda res, r: f"{sum(r['revenue'].values()):.0f}"),
    ("profit evaluations worker/local", lambda res, r: f"{r['profit_offloaded']}/{r['profit_local']}"),
    ("map sha256", lambda res, r: r["map_sha256"][:16]),
    ("cells classified: confident correct / incorrect",
     lambda res, r: f"{r['classification']['confident_correct_of_classified']:.3f} / "
                    f"{r['classification']['confident_incorrect_of_classified']:.3f}"
                    if "classification" in r else "-"),
    ("coalitions formed / loop closes",
     lambda res, r: f"{r['coalitions']['formed']} / {r['loop_closes']}" if "coalitions" in r else "-"),
    ("scan error before / after adjustment [cm]",
     lambda res, r: f"{100 * r['scan_error_before_adjustment_m']:.1f} / {100 * r['scan_error_adjusted_m']:.1f}"
     if r.get("scans_adjusted") else "-"),
    ("wall time [s]", lambda res, r: f"{r['wall_s']:.1f}"),
    ("ticks per second", lambda res, r: f"{r['ticks_per_s']:.1f}"),
]


def summary_table(results: list[MissionResult]) -> str:
    """The missions side by side; the first is the main one, the others baselines."""
    headers = ["mission summary"] + [f"{res.config.robots} robot{'s' if res.config.robots > 1 else ''}"
                                     + ("" if i == 0 else " (baseline)") for i, res in enumerate(results)]
    rows = [[name] + [fmt(res, res.report) for res in results] for name, fmt in SUMMARY_ROWS]
    if len(results) > 1:
        main, base = results[0].report["area_mapped"], results[1].report["area_mapped"]
        rows.append(["area mapped, main / baseline", f"{main / base:.2f}x" if base > 0 else "-", ""])
    widths = [max(len(row[i]) for row in [headers, *rows]) for i in range(len(headers))]
    lines = ["  ".join(cell.ljust(w) if i == 0 else cell.rjust(w)
                       for i, (cell, w) in enumerate(zip(row, widths, strict=True)))
             for row in [headers, *rows]]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def run_command(args: argparse.Namespace) -> int:
    cfg = config_from_args(args)  # every check before the simulator is even imported
    from agora.deploy.mission import open_mission_recording, run_mission
    from agora.sim.conductor import MissionStalled

    progress = ProgressLine(cfg.steps, enabled=not args.quiet)
    print(f"agora run: {cfg.robots} robots, floor {cfg.floor}, seed {cfg.seed}, {cfg.steps} steps, "
          f"{cfg.workers} workers, emax {cfg.emax:g}, sensor {cfg.sensor}", file=sys.stderr)

    recording = open_mission_recording(cfg)
    try:
        if recording is not None and recording.live_url:
            print(f"live viewer: {recording.live_url}", file=sys.stderr, flush=True)
        try:
            results = [asyncio.run(interruptible(run_mission(cfg, progress=progress, recording=recording)))]
        except MissionStalled as exc:
            print(f"agora run: the mission cannot go on: {exc}", file=sys.stderr)
            return EXIT_STALLED
        if args.baseline:
            base = dataclasses.replace(cfg, robots=args.baseline, record=False, live=False, out=cfg.out / "baseline")
            print(f"baseline: the same mission with {base.robots} robot(s)", file=sys.stderr, flush=True)
            results.append(asyncio.run(interruptible(
                run_mission(base, progress=ProgressLine(base.steps, enabled=not args.quiet)))))
        print(summary_table(results))
        print(f"stopped after {results[0].report['iterations']} iterations: {results[0].report['stop_reason']}")
        outputs = [str(cfg.out / "metrics.json"), str(cfg.out / "map.png")]
        if cfg.record:
            outputs.append(str(cfg.out / "recording.rrd"))
        print(f"wrote {', '.join(outputs)}", flush=True)
        if recording is not None and recording.live_url:
            wait_for_signal(f"the live viewer stays up at {recording.live_url}; Ctrl-C to quit")
    finally:
        if recording is not None:
            recording.close()
    if results[0].report["stop_reason"] == "every robot is gone":
        print("agora run: the mission cannot go on: every robot is gone (their liveliness tokens went)",
              file=sys.stderr)
        return EXIT_STALLED
    return 0


def wait_for_signal(announcement: str) -> None:
    """Print ``announcement`` and block until SIGINT or SIGTERM."""
    asyncio.run(until_stop_signal(lambda: print(announcement, file=sys.stderr, flush=True)))
