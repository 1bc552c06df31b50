"""``agora run``: progress while the mission runs, a summary table at the end."""

from __future__ import annotations

import argparse
import asyncio
import sys
import time

from deploy.mission import MissionConfig, MissionResult, run_mission


def config_from_args(args: argparse.Namespace) -> MissionConfig:
    overrides = {name: getattr(args, name) for name in
                 ("robots", "mode", "floor", "seed", "steps", "workers", "emax", "out", "live", "record")}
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


def summary_table(result: MissionResult) -> str:
    r = result.report
    rows = [
        ("robots", f"{result.config.robots}"),
        ("iterations", f"{r['iterations']} ({r['stop_reason']})"),
        ("area mapped (fraction of floor)", f"{r['area_mapped']:.4f}"),
        ("avg map error [cells^2]", f"{r['avg_map_error']:.2f}"),
        ("avg position error [cells]", f"{r['avg_position_error_cells']:.2f}"),
        ("occupancy agreement", f"{r['occupancy_agreement']:.4f}"),
        ("moves", f"{r['moves']}"),
        ("local maps submitted", f"{r['local_maps_submitted']} ({r['local_maps_refused']} refused)"),
        ("revenue", "  ".join(f"{rid} {v:.0f}" for rid, v in r["revenue"].items()) or "-"),
        ("profit evaluations (worker/local)", f"{r['profit_offloaded']}/{r['profit_local']}"),
        ("map sha256", r["map_sha256"][:16]),
        ("wall time [s]", f"{r['wall_s']:.1f} ({r['ticks_per_s']:.1f} ticks/s)"),
    ]
    width = max(len(k) for k, _ in rows)
    lines = [f"  {k:<{width}}  {v}" for k, v in rows]
    return "\n".join(["mission summary", *lines])


def run_command(args: argparse.Namespace) -> int:
    cfg = config_from_args(args)
    progress = ProgressLine(cfg.steps, enabled=not args.quiet)
    print(f"agora run: {cfg.robots} robots, floor {cfg.floor}, seed {cfg.seed}, {cfg.steps} steps, "
          f"{cfg.workers} workers, emax {cfg.emax:g}", file=sys.stderr)

    def on_live(url: str) -> None:
        print(f"live viewer: {url}", file=sys.stderr, flush=True)

    result = asyncio.run(run_mission(cfg, progress=progress, on_live=on_live))
    print(summary_table(result))
    outputs = [str(cfg.out / "metrics.json")]
    if cfg.record:
        outputs.append(str(cfg.out / "recording.rrd"))
    print(f"wrote {', '.join(outputs)}")
    return 0
