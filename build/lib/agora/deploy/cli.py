"""The ``agora`` command line.

- ``agora run``: a whole simulated mission in one process (the embedded default).
- ``agora agent KIND``: one actor as a daemon with a Zenoh configuration.
- ``agora router``: a router-mode Zenoh session for a site.
- ``agora vision``: the obstacle classifier's dataset, training and test application.
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import sys
from pathlib import Path

from agora.agents.runtime.signals import EXIT_INTERRUPTED
from agora.agents.runtime.zenoh_config import add_zenoh_args


def _run_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="run a simulated mission in one process")
    p.add_argument("--robots", type=int, help="number of robots (default 4)")
    p.add_argument("--mode", choices=["independent", "collaboration"], help="exploration mode")
    p.add_argument("--floor", help="generated floor name (office, office-large, open) or a PNG/PGM path")
    p.add_argument("--seed", type=int, help="seed of every random choice")
    p.add_argument("--steps", type=int, help="lockstep iterations")
    p.add_argument("--workers", type=int, help="compute workers (0: robots compute alone)")
    p.add_argument("--emax", type=float, help="maximum error the aggregator pays for [cells^2]")
    p.add_argument("--out", type=Path, help="output folder for metrics.json and recording.rrd")
    p.add_argument("--live", action="store_true", default=None, help="serve the Rerun web viewer on localhost")
    p.add_argument("--no-record", dest="record", action="store_false", default=None,
                   help="do not write recording.rrd")
    p.add_argument("--sensor", choices=["ideal", "camera"],
                   help="ideal footprint scans (default) or rendered camera frames the robots classify")
    p.add_argument("--routes", choices=["local-maps", "terrain"],
                   help="wide-area routes over local maps (default) or over the shared map's known free terrain")
    p.add_argument("--explorers", type=int, metavar="N",
                   help="--mode collaboration: explorers a supervisor takes (default 1, as fig. 3.2)")
    p.add_argument("--obstacle-model", type=Path,
                   help="--sensor camera: the robots' obstacle model file (default: the shipped "
                        "deploy/models/obstacles.msgpack, trained on many scenes)")
    p.add_argument("--robot-model", type=Path,
                   help="--sensor camera --mode collaboration: the robot-recognition model explorers find their "
                        "supervisor in their frames with (default: the shipped deploy/models/robots.msgpack)")
    p.add_argument("--vision-training-frames", type=int, metavar="N",
                   help="--sensor camera: instead of a model file, first train a model on N labelled views "
                        "of this mission's own floor and scene (e.g. 600; default 0: the shipped model)")
    p.add_argument("--config", type=Path, help="a mission TOML file ([mission] table)")
    p.add_argument("--baseline", type=int, metavar="N",
                   help="also run the same mission with N robots and show both in the summary")
    p.add_argument("--quiet", action="store_true", help="no progress lines")


def _agent_parser(sub: argparse._SubParsersAction) -> None:
    from agora.deploy.daemon import AGENT_KINDS

    p = sub.add_parser("agent", help="run one actor as a daemon")
    p.add_argument("kind", choices=sorted(AGENT_KINDS))
    p.add_argument("--id", help="actor id (robots: r1, r2, ...; workers: w1, ...)")
    p.add_argument("--mission", default="sim", help="mission name (key prefix agora/{mission})")
    p.add_argument("--robots", type=int, default=1, help="world: robots r1..rN it hosts")
    p.add_argument("--floor", default="office", help="world: floor name or image path")
    p.add_argument("--seed", type=int, default=0, help="world: seed")
    p.add_argument("--emax", type=float, default=40.0, help="aggregator, arbiter and robots: emax [cells^2]")
    p.add_argument("--env-cells", type=int, default=504, help="aggregator: environment side [cells]")
    p.add_argument("--journal", type=Path, help="aggregator: durable log to replay on start and append to")
    p.add_argument("--period", type=float, default=0.05,
                   help="robot: seconds between iterations; coalition-arbiter: seconds per arbiter tick (running free)")
    p.add_argument("--sensor", choices=["ideal", "camera"], default="ideal",
                   help="world: ideal footprint scans or rendered camera frames")
    p.add_argument("--obstacle-model", type=Path, default=Path(__file__).resolve().parent / "models" /
                   "obstacles.msgpack", help="robot: obstacle model for camera frames (default: the shipped one)")
    p.add_argument("--routes", choices=["local-maps", "terrain"], default="local-maps",
                   help="robot: wide-area routes over local maps or over the shared map's known free terrain")
    p.add_argument("--save", type=Path, help="recorder: write an .rrd here")
    add_zenoh_args(p)


def _router_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("router", help="run a Zenoh router for a site")
    add_zenoh_args(p)


def _calibrate_main():  # noqa: ANN202 - imported late: it pulls in the simulator
    from agora.deploy.calibrate import main

    return main


def _calibrate_loop_main():  # noqa: ANN202
    from agora.deploy.calibrate_loop import main

    return main


def _sweep_main():  # noqa: ANN202
    from agora.deploy.sweep import main

    return main


def _vision_main():  # noqa: ANN202
    from agora.deploy.vision import main

    return main


PASSTHROUGH = {"calibrate": _calibrate_main, "calibrate-loop": _calibrate_loop_main, "sweep": _sweep_main,
               "vision": _vision_main}


def _passthrough_parser(sub: argparse._SubParsersAction, name: str, help_text: str) -> None:
    p = sub.add_parser(name, help=help_text, add_help=False)
    p.add_argument("rest", nargs=argparse.REMAINDER)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="agora", description=__doc__.splitlines()[0])
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more logging")
    sub = parser.add_subparsers(dest="command", required=True)
    _run_parser(sub)
    _agent_parser(sub)
    _router_parser(sub)
    _passthrough_parser(sub, "calibrate", "exploration statistics for a robot file, from simulated missions")
    _passthrough_parser(sub, "calibrate-loop", "map-adjustment accuracy for a robot file, from simulated paths")
    _passthrough_parser(sub, "sweep", "run every combination of a campaign's parameters; write results")
    _passthrough_parser(sub, "vision", "the obstacle classifier: make a labelled dataset, train a model, test it")
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] in PASSTHROUGH:  # commands with parsers of their own
        logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
        try:
            return PASSTHROUGH[argv[0]]()(argv[1:])
        except KeyboardInterrupt:
            print(f"agora {argv[0]}: interrupted", file=sys.stderr)
            return EXIT_INTERRUPTED
        except ValueError as exc:
            print(f"agora {argv[0]}: {exc}", file=sys.stderr)
            return 2
    args = build_parser().parse_args(argv)
    level = logging.WARNING - 10 * args.verbose
    logging.basicConfig(level=level, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        if args.command == "run":
            from agora.deploy.run_command import run_command

            return run_command(args)
        if args.command == "agent":
            from agora.deploy.daemon import run_agent

            return asyncio.run(run_agent(args))
        if args.command == "router":
            from agora.deploy.daemon import run_router

            return run_router(args)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except ValueError as exc:
        print(f"agora: {exc}", file=sys.stderr)
        return 2
    return 1


if __name__ == "__main__":
    sys.exit(main())
