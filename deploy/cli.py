"""The ``agora`` command line: simulated missions, daemons across machines, campaigns and tools.

- ``agora run``: a whole simulated mission in one process (the embedded default).
- ``agora agent KIND``: one actor as a daemon with a Zenoh configuration.
- ``agora router``: a router-mode Zenoh session for a site.
- ``agora sweep``: every combination of a campaign's parameters, over seeds.
- ``agora journal``: check an aggregator's journal, recover its intact records.
- ``agora vision``: the obstacle classifier's dataset, training and test application.
- ``agora secure init``: a secured mesh (TLS, credentials, access control) in one folder.
- ``agora up``, ``agora status``, ``agora top``: launch plans and what runs on the mesh.

``agora COMMAND --help`` shows each command's options and their defaults.
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import sys
from pathlib import Path

from agora.agents.runtime.signals import EXIT_INTERRUPTED
from agora.agents.runtime.zenoh_config import add_zenoh_args
from agora.deploy import cli_args
from agora.deploy.cli_args import DefaultsHelpFormatter, integer, mission_default, name, number, plain
from agora.deploy.journal_command import add_journal_parser


def _run_parser(sub: argparse._SubParsersAction) -> None:
    d = mission_default
    p = sub.add_parser("run", help="run a simulated mission in one process", formatter_class=DefaultsHelpFormatter,
                       description="Run a whole simulated mission in one process: a Zenoh router on a free "
                                   "loopback port, every actor with its own session, the lockstep clock. "
                                   "Writes metrics.json, map.png and recording.rrd to --out. The defaults are "
                                   "MissionConfig's; a --config file sets any of its fields.")
    p.add_argument("--robots", type=integer(), help=f"number of robots {d('robots')}")
    p.add_argument("--mode", choices=["independent", "collaboration"], help=f"exploration mode {d('mode')}")
    p.add_argument("--floor", help=f"generated floor name (office, office-large, open) or a PNG/PGM path {d('floor')}")
    p.add_argument("--seed", type=integer(), help=f"seed of every random choice {d('seed')}")
    p.add_argument("--steps", type=integer(), help=f"lockstep iterations {d('steps')}")
    p.add_argument("--workers", type=integer(), help=f"compute workers (0: robots compute alone) {d('workers')}")
    p.add_argument("--emax", type=number(), help=f"maximum error the aggregator pays for [cells^2] {d('emax')}")
    p.add_argument("--out", type=Path, help=f"output folder for metrics.json and recording.rrd {d('out')}")
    p.add_argument("--live", action="store_true", default=None, help="serve the Rerun web viewer on localhost")
    p.add_argument("--no-record", dest="record", action="store_false", default=None,
                   help="do not write recording.rrd")
    p.add_argument("--sensor", choices=["ideal", "camera"],
                   help=f"ideal footprint scans or rendered camera frames the robots classify {d('sensor')}")
    p.add_argument("--routes", choices=["local-maps", "terrain"],
                   help=f"wide-area routes over local maps or over the shared map's known free terrain {d('routes')}")
    p.add_argument("--explorers", type=integer(), metavar="N",
                   help=f"--mode collaboration: explorers a supervisor takes, as fig. 3.2 {d('explorers')}")
    p.add_argument("--obstacle-model", type=Path,
                   help="--sensor camera: the robots' obstacle model file (default: the shipped "
                        "deploy/models/obstacles.msgpack, trained on many scenes)")
    p.add_argument("--robot-model", type=Path,
                   help="--sensor camera --mode collaboration: the robot-recognition model explorers find their "
                        "supervisor in their frames with (default: the shipped deploy/models/robots.msgpack)")
    p.add_argument("--vision-training-frames", type=integer(), metavar="N",
                   help="--sensor camera: instead of a model file, first train a model on N labelled views "
                        f"of this mission's own floor and scene (e.g. 600; 0: the shipped model) "
                        f"{d('vision_training_frames')}")
    p.add_argument("--config", type=Path, help="a mission TOML file ([mission] table); flags given win over it")
    p.add_argument("--baseline", type=integer(lo=1), metavar="N",
                   help="also run the same mission with N robots and show both in the summary")
    p.add_argument("--quiet", action="store_true", help="no progress lines")


def _agent_parser(sub: argparse._SubParsersAction) -> None:
    from agora.deploy.daemon import AGENT_KINDS

    p = sub.add_parser("agent", help="run one actor as a daemon", formatter_class=DefaultsHelpFormatter,
                       description="Run one actor as a daemon with a Zenoh configuration, free-running "
                                   "(no lockstep clock); it stops cleanly on SIGINT or SIGTERM.")
    p.add_argument("kind", choices=sorted(AGENT_KINDS), help="the actor to run")
    p.add_argument("--id", type=name, help="actor id (robots: r1, r2, ...; workers: w1, ...; default: per kind)")
    p.add_argument("--mission", type=name, default="sim", help="mission name (key prefix agora/{mission})")
    p.add_argument("--robots", type=integer(lo=1), default=1, help="world: robots r1..rN it hosts")
    p.add_argument("--floor", default="office", help="world: floor name or image path")
    p.add_argument("--seed", type=integer(lo=0), default=0, help="world: seed")
    p.add_argument("--emax", type=number(above=0), default=40.0,
                   help="aggregator, arbiter and robots: emax [cells^2]")
    p.add_argument("--env-cells", type=integer(lo=1), default=504, help="aggregator: environment side [cells]")
    p.add_argument("--journal", type=Path, help="aggregator: durable log to replay on start and append to")
    p.add_argument("--period", type=number(above=0), default=0.05,
                   help="robot: seconds between iterations; coalition-arbiter: seconds per arbiter tick (running free)")
    p.add_argument("--sensor", choices=["ideal", "camera"], default="ideal",
                   help="world: ideal footprint scans or rendered camera frames")
    p.add_argument("--obstacle-model", type=Path, default=Path(__file__).resolve().parent / "models" /
                   "obstacles.msgpack", help="robot: obstacle model for camera frames (default: the shipped one)")
    p.add_argument("--routes", choices=["local-maps", "terrain"], default="local-maps",
                   help="robot: wide-area routes over local maps or over the shared map's known free terrain")
    p.add_argument("--save", type=Path, help="recorder: write an .rrd here (default: serve the live viewer)")
    p.add_argument("--heartbeat", type=number(above=-1e-9), default=30.0, metavar="S",
                   help="seconds between the daemon's status lines (0: none)")
    add_zenoh_args(p)


def _router_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("router", help="run a Zenoh router for a site", formatter_class=DefaultsHelpFormatter,
                       description="Run a router-mode Zenoh session for a site; it stops on SIGINT or SIGTERM.")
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


def _secure_main():  # noqa: ANN202
    from agora.deploy.secure.init import main

    return main


PASSTHROUGH = {"calibrate": _calibrate_main, "calibrate-loop": _calibrate_loop_main, "sweep": _sweep_main,
               "vision": _vision_main, "secure": _secure_main}


def _passthrough_parser(sub: argparse._SubParsersAction, name: str, help_text: str) -> None:
    p = sub.add_parser(name, help=help_text, add_help=False, description=help_text)
    p.add_argument("rest", nargs=argparse.REMAINDER)


def build_parser() -> argparse.ArgumentParser:
    parser = cli_args.parser(prog="agora", description=plain(__doc__))
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more logging (-vv: debug)")
    sub = parser.add_subparsers(dest="command", required=True)
    _run_parser(sub)
    _agent_parser(sub)
    _router_parser(sub)
    add_journal_parser(sub, DefaultsHelpFormatter)
    from agora.deploy import launch, status

    status.add_parser(sub, "status", "list every live actor on the mesh with its stats", live=False)
    status.add_parser(sub, "top", "the same as a live table that refreshes", live=True)
    launch.add_parser(sub)
    _passthrough_parser(sub, "calibrate", "exploration statistics for a robot file, from simulated missions")
    _passthrough_parser(sub, "calibrate-loop", "map-adjustment accuracy for a robot file, from simulated paths")
    _passthrough_parser(sub, "sweep", "run every combination of a campaign's parameters; write results")
    _passthrough_parser(sub, "vision", "the obstacle classifier: make a labelled dataset, train a model, test it")
    _passthrough_parser(sub, "secure", "secure init DIR --robots N: CA, certificates, credentials, ACL and configs")
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] in PASSTHROUGH:  # commands with parsers of their own
        return _passthrough(argv[0], argv[1:])
    args = build_parser().parse_args(argv)
    level = logging.WARNING - 10 * args.verbose
    logging.basicConfig(level=level, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        return _dispatch(args)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except ValueError as exc:
        print(f"agora: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:
        from agora.agents.aggregator.journal import JournalDamaged

        if not isinstance(exc, JournalDamaged):
            raise
        print(f"agora: {exc}", file=sys.stderr)  # the aggregator refuses to start from a damaged journal
        return 1


def _passthrough(command: str, argv: list[str]) -> int:
    """Run a command that parses its own arguments; its ValueError is a usage error (exit 2)."""
    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        return PASSTHROUGH[command]()(argv)
    except KeyboardInterrupt:
        print(f"agora {command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except ValueError as exc:
        print(f"agora {command}: {exc}", file=sys.stderr)
        return 2


def _dispatch(args: argparse.Namespace) -> int:
    """Run the parsed command; each command's module is imported only when that command runs."""
    if args.command == "run":
        from agora.deploy.run_command import run_command

        return run_command(args)
    if args.command == "agent":
        from agora.deploy.daemon import run_agent

        return asyncio.run(run_agent(args))
    if args.command == "up":
        from agora.deploy import launch

        return launch.main(args)
    if args.command in ("status", "top"):
        from agora.deploy import status

        return asyncio.run(status.status(args) if args.command == "status" else status.top(args))
    if args.command == "router":
        from agora.deploy.daemon import run_router

        return run_router(args)
    if args.command == "journal":
        from agora.deploy.journal_command import run_journal

        return run_journal(args)
    return 1


if __name__ == "__main__":
    sys.exit(main())
