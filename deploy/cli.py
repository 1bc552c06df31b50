"""The ``agora`` command line: simulated missions, daemons across machines, campaigns and tools.

- ``agora run``: a whole simulated mission in one process (the embedded default).
- ``agora agent KIND``: one actor as a daemon with a Zenoh configuration.
- ``agora router``: a router-mode Zenoh session for a site.
- ``agora sweep``: every combination of a campaign's parameters, over seeds.
- ``agora journal``: check an aggregator's journal, recover its intact records.
- ``agora map save``: a running deployment's map as map_server files.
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
from agora.deploy.cli_args import DefaultsHelpFormatter, integer, mission_default, name, number, plain, shared_default
from agora.deploy.journal_command import add_journal_parser
from agora.deploy.map_command import add_map_parser
from agora.deploy.mission_flags import AGENT_FIELDS, AGENT_RENAMED, RUN_FIELDS, add_mission_flags, mission_spec


def _run_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="run a simulated mission in one process", formatter_class=DefaultsHelpFormatter,
                       description="Run a whole simulated mission in one process: a Zenoh router on a free "
                                   "loopback port, every actor with its own session, the lockstep clock. "
                                   "Writes metrics.json, map.png and recording.rrd to --out. The defaults are "
                                   "MissionConfig's; a --config file sets any of its fields.")
    add_mission_flags(p, RUN_FIELDS)
    p.add_argument("--live", action="store_true", default=None, help="serve the Rerun web viewer on localhost")
    p.add_argument("--no-record", dest="record", action="store_false", default=None,
                   help="do not write recording.rrd")
    p.add_argument("--config", type=Path, help="a mission TOML file ([mission] table); flags given win over it")
    p.add_argument("--baseline", type=integer(lo=1), metavar="N",
                   help="also run the same mission with N robots and show both in the summary")
    p.add_argument("--quiet", action="store_true", help="no progress lines")


def _agent_parser(sub: argparse._SubParsersAction) -> None:
    from agora.deploy.daemon import AGENT_KINDS

    p = sub.add_parser("agent", help="run one actor as a daemon", formatter_class=DefaultsHelpFormatter,
                       description="Run one actor as a daemon with a Zenoh configuration, free-running "
                                   "(no lockstep clock); it stops cleanly on SIGINT or SIGTERM. Every daemon of "
                                   "a deployment is given the same mission file (--mission FILE.toml, the "
                                   "[mission] table agora run --config reads), so that all run the same market "
                                   "constants, planner, mode, routes, explorers, robot file and floor; the "
                                   "mission flags below, where given, win over the file.")
    p.add_argument("kind", choices=sorted(AGENT_KINDS), help="the actor to run")
    p.add_argument("--id", type=name, help="actor id (robots: r1, r2, ...; workers: w1, ...; default: per kind)")
    p.add_argument("--mission", type=mission_spec, default=None, metavar="FILE.toml|NAME",
                   help="the mission: a mission file ([mission] table; its 'mission' key is the key prefix), "
                        f"or only a name, the key prefix agora/NAME, with every setting at its default "
                        f"{mission_default('mission')}")
    add_mission_flags(p, AGENT_FIELDS, renamed=AGENT_RENAMED)
    p.add_argument("--driver", metavar="SPEC",
                   help="robot: its driver, SCHEME[:ARGUMENT]: sim, or a scheme an installed package adds under "
                        "the agora.drivers entry points (default: the robot file's driver key, else sim)")
    p.add_argument("--journal", type=Path, help="aggregator: durable log to replay on start and append to")
    p.add_argument("--period", type=number(above=0), metavar="S",
                   help="robot: seconds between iterations; coalition-arbiter: seconds per arbiter tick "
                        f"(running free) {shared_default('PERIOD_S')}")
    p.add_argument("--save", type=Path, help="recorder: write an .rrd here (default: serve the live viewer)")
    p.add_argument("--web", type=integer(lo=0), metavar="PORT",
                   help="recorder: serve the live web viewer on this port (0: a free one; default: a free one "
                        "unless --save is given)")
    p.add_argument("--web-bind", default="127.0.0.1", metavar="ADDRESS",
                   help="recorder: the address the web viewer and its data stream listen on (0.0.0.0: every "
                        "interface, for a browser on another host)")
    p.add_argument("--heartbeat", type=number(above=-1e-9), default=30.0, metavar="S",
                   help="seconds between the daemon's status lines (0: none)")
    add_zenoh_args(p)


def _status_parser(sub: argparse._SubParsersAction, name: str, help_text: str, *, live: bool) -> None:
    """``agora status`` and ``agora top`` (deploy/status.py, which imports Zenoh: only once they run)."""
    p = sub.add_parser(name, help=help_text, formatter_class=DefaultsHelpFormatter, description=help_text)
    p.add_argument("--mission", default="sim", help="mission name (key prefix agora/{mission})")
    p.add_argument("--timeout", type=float, default=2.0, metavar="S", help="seconds to wait for each answer")
    if live:
        p.add_argument("--period", type=float, default=2.0, metavar="S", help="seconds between refreshes")
    else:
        p.add_argument("--json", action="store_true", help="a JSON list of actors, each with its stats")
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
    add_map_parser(sub, DefaultsHelpFormatter)
    from agora.deploy import launch

    _status_parser(sub, "status", "list every live actor on the mesh with its stats", live=False)
    _status_parser(sub, "top", "the same as a live table that refreshes", live=True)
    launch.add_parser(sub)
    _passthrough_parser(sub, "calibrate", "exploration statistics for a robot file, from simulated missions")
    _passthrough_parser(sub, "calibrate-loop", "map-adjustment accuracy for a robot file, from simulated paths")
    _passthrough_parser(sub, "sweep", "run every combination of a campaign's parameters; write results")
    _passthrough_parser(sub, "vision", "the obstacle classifier: make a labelled dataset, train a model, test it")
    _passthrough_parser(sub, "secure", "secure init DIR --robots N: CA, certificates, credentials, ACL and configs")
    return parser


def _command(args: argparse.Namespace) -> int:
    """Run the parsed command (each imported only when it runs: the parser stays quick)."""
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
    if args.command == "map":
        from agora.deploy.map_command import run_map

        return asyncio.run(run_map(args))
    return 1


def _passthrough(argv: list[str]) -> int:
    """A command with a parser of its own (``agora sweep ...``)."""
    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        return PASSTHROUGH[argv[0]]()(argv[1:])
    except KeyboardInterrupt:
        print(f"agora {argv[0]}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except ValueError as exc:
        print(f"agora {argv[0]}: {exc}", file=sys.stderr)
        return 2


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] in PASSTHROUGH:
        return _passthrough(argv)
    args = build_parser().parse_args(argv)
    level = logging.WARNING - 10 * args.verbose
    logging.basicConfig(level=level, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        return _command(args)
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


if __name__ == "__main__":
    sys.exit(main())
