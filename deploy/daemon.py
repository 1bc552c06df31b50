"""``agora agent KIND`` and ``agora router``: actors as daemons across machines.

Each daemon opens one Zenoh session from the shared flags (``--config``,
``--mode``, ``--connect``, ``--listen``, ``--cfg``), runs its actor free (no
lockstep clock: real robots run free, as in the thesis) and stops cleanly on
SIGINT or SIGTERM, closing its session on every exit path.
"""

from __future__ import annotations

import argparse
import asyncio
import itertools
import logging
import re
import sys
from pathlib import Path

from typing import TYPE_CHECKING

from agora.agents.runtime.signals import EXIT_INTERRUPTED, on_stop_signal, until_stop_signal
from agora.agents.runtime.zenoh_config import config_from_args

if TYPE_CHECKING:  # imported where used: building the command line's parser must stay quick
    import zenoh

    from agora.deploy.mission_config import MissionConfig

    from agora.agents.runtime.actor import Actor
    from agora.agents.runtime.bus import Bus

log = logging.getLogger(__name__)


def _world(bus: Bus, args: argparse.Namespace, cfg: MissionConfig) -> Actor:
    from agora.deploy.mission_actors import mission_floor, world_state
    from agora.sim.world import WorldActor

    return WorldActor(bus, world_state(cfg, mission_floor(cfg)), lockstep=False)


def _aggregator(bus: Bus, args: argparse.Namespace, cfg: MissionConfig) -> Actor:
    from agora.agents.aggregator.actor import MapAggregator
    from agora.agents.aggregator.journal import Journal
    from agora.deploy.mission_actors import aggregator_store, mission_floor

    store = aggregator_store(cfg, mission_floor(cfg))
    journal = Journal(args.journal) if args.journal else None
    return MapAggregator(bus, store, lockstep=False, journal=journal)


def _arbiter(bus: Bus, args: argparse.Namespace, cfg: MissionConfig) -> Actor:
    from agora.agents.arbiter.actor import CoalitionArbiter
    from agora.deploy.mission_actors import mission_floor

    return CoalitionArbiter(bus, economy=cfg.economy, lockstep=False, actor_id=args.id or "coalition-arbiter",
                            tick_period_s=_period_s(args), cell_m=mission_floor(cfg).cell_m)


def _worker(bus: Bus, args: argparse.Namespace, cfg: MissionConfig) -> Actor:
    from agora.agents.worker import Worker

    return Worker(bus, args.id or "w1")  # a request carries everything its answer depends on


def _robot(bus: Bus, args: argparse.Namespace, cfg: MissionConfig) -> Actor:
    from agora.agents.robot import RobotActor
    from agora.deploy.mission_actors import daemon_obstacle_model, robot_config
    from agora.drivers.registry import driver_factory

    rid = args.id or "r1"
    config = robot_config(cfg, rid, lockstep=False, obstacle_model=daemon_obstacle_model(cfg),
                          period_s=_period_s(args))
    factory, argument = driver_factory(_driver_spec(args, cfg))
    return RobotActor(bus, factory(bus, rid, argument), config)


def _driver_spec(args: argparse.Namespace, cfg: MissionConfig) -> str:
    """``--driver``, else the robot file's ``driver`` key, else sim (drivers/registry.py)."""
    from agora.drivers.registry import choose_spec

    assert cfg.robot_file is not None
    return choose_spec(args.driver, cfg.robot_file.read_text(encoding="utf-8"), source=str(cfg.robot_file))


def _recorder(bus: Bus, args: argparse.Namespace, cfg: MissionConfig) -> Actor:
    from agora.agents.recorder import Recorder
    from agora.agents.recording import RecordingTarget, open_recording
    from agora.deploy.mission_actors import mission_floor

    live = args.save is None or args.web is not None
    recording = open_recording(RecordingTarget(save_path=args.save, live=live, web_port=args.web or 0, grpc_port=0,
                                               bind=args.web_bind), recording_id=f"{cfg.mission}-live")
    if recording.live_url:
        print(f"live viewer: {recording.live_url}", file=sys.stderr, flush=True)
    floor = mission_floor(cfg)
    recorder = Recorder(bus, recording, env_cells=floor.size_cells, cell_m=floor.cell_m, map_every=0,
                        log_scans=cfg.log_scans)
    recorder.every(MAP_EVERY_S, lambda: recorder.log_map(recorder.last_tick))
    return recorder


MAP_EVERY_S = 2.0
"""A free-running recorder logs the shared map this often (there is no clock tick to count)."""
AGENT_KINDS = {"world": _world, "map-aggregator": _aggregator, "coalition-arbiter": _arbiter, "worker": _worker,
               "robot": _robot, "recorder": _recorder}


def _period_s(args: argparse.Namespace) -> float:
    from agora.schemas import defaults

    return args.period if args.period is not None else defaults.PERIOD_S


def mission_config(args: argparse.Namespace) -> MissionConfig:
    """The mission this daemon is part of: ``--mission FILE.toml`` (or a name) with the mission flags over it.

    ConfigError (a ValueError) in one line naming the flag, or the file and its field."""
    from agora.deploy.mission_flags import AGENT_FIELDS, AGENT_RENAMED, mission_from_args

    spec = args.mission
    if isinstance(spec, Path):
        return mission_from_args(args, AGENT_FIELDS, file=spec, renamed=AGENT_RENAMED)
    return mission_from_args(args, AGENT_FIELDS, file=None, mission=spec, renamed=AGENT_RENAMED)


def zenoh_config(args: argparse.Namespace) -> zenoh.Config:
    """The session's configuration from the Zenoh flags; ValueError in one line if Zenoh refuses them."""
    import zenoh

    try:
        return config_from_args(args)
    except zenoh.ZError as exc:
        found = re.search(r'msg: "(.*?)(?: at /[^"]*)?"', str(exc))
        raise ValueError(f"the Zenoh flags are refused: {found.group(1) if found else str(exc).splitlines()[0]}") \
            from None


def check_agent_args(args: argparse.Namespace) -> MissionConfig:
    """What argparse cannot check, before a session opens: the mission, then the kind's own flags.

    Returns the mission; raises ValueError (or JournalDamaged) naming the flag or the file's field."""
    cfg = mission_config(args)  # floor, robot file, planner, models: MissionConfig checks them all
    if args.kind == "map-aggregator" and args.journal:
        from agora.agents.aggregator.journal import Journal

        Journal(args.journal).check()  # a damaged journal: the aggregator does not start
    if args.kind == "robot":
        from agora.deploy.mission_actors import daemon_obstacle_model
        from agora.drivers.registry import driver_factory

        daemon_obstacle_model(cfg)
        try:
            driver_factory(_driver_spec(args, cfg))  # an unknown scheme: one line before any session
        except ValueError as exc:
            raise ValueError(f"argument --driver: {exc}" if args.driver else str(exc)) from None
    if args.kind == "recorder" and args.save is not None and not args.save.parent.is_dir():
        raise ValueError(f"--save: the folder {args.save.parent} does not exist")
    return cfg


async def open_bus_retrying(conf: zenoh.Config, *, mission: str, name: str, what: str,
                            first_wait_s: float = 0.5, longest_wait_s: float = 10.0) -> Bus | None:
    """A session on the mesh; while no router answers, try again with backoff (one line a try).

    None if a stop signal came first.
    """
    import zenoh

    from agora.agents.runtime.bus import Bus, zenoh_reason

    stop = asyncio.Event()
    remove = on_stop_signal(stop.set)
    wait_s = first_wait_s
    try:
        for attempt in itertools.count(1):
            try:
                return Bus.open(conf, mission=mission, name=name)
            except zenoh.ZError as exc:
                print(f"{what}: cannot reach the mesh ({zenoh_reason(exc)}); try {attempt}, again in {wait_s:g} s",
                      file=sys.stderr, flush=True)
            try:
                await asyncio.wait_for(stop.wait(), wait_s)
                return None
            except TimeoutError:
                wait_s = min(wait_s * 2, longest_wait_s)
        return None  # unreachable: the loop above only ends by returning
    finally:
        remove()


def _settings(args: argparse.Namespace, cfg: MissionConfig) -> str:
    """What a daemon says it runs with, on its "running" line: the settings its kind reads from the mission."""
    if args.kind == "robot":
        return (f"; driver {_driver_spec(args, cfg)}, {cfg.mode}, planner {cfg.planner}, routes {cfg.routes}, "
                f"emax {cfg.emax:g}, ks {cfg.ks:g}"
                + (f", explorers {cfg.explorers}" if cfg.mode == "collaboration" else ""))
    if args.kind == "world":
        return f"; floor {cfg.floor}, robots {cfg.robots}, seed {cfg.seed}, {cfg.sensor} sensor, {cfg.start} start"
    if args.kind in ("map-aggregator", "coalition-arbiter"):
        return f"; floor {cfg.floor}, emax {cfg.emax:g}"
    return ""


async def _heartbeat(actor: Actor, period_s: float) -> None:
    from agora.deploy.status import heartbeat_line

    while await actor.sleep(period_s):
        print(heartbeat_line(actor.stats()), file=sys.stderr, flush=True)


async def run_agent(args: argparse.Namespace) -> int:
    """Run one actor until a signal or a failure; 0 on a clean stop.

    Its flags are checked first (:func:`check_agent_args`): a bad one raises before any session opens.
    While no router answers, the session is tried again with backoff.
    """
    cfg = check_agent_args(args)
    conf = zenoh_config(args)
    what = f"agora agent {args.kind} {args.id or ''}".rstrip()
    bus = await open_bus_retrying(conf, mission=cfg.mission, name=f"{args.kind}/{args.id or ''}", what=what)
    if bus is None:
        return EXIT_INTERRUPTED
    try:
        actor = AGENT_KINDS[args.kind](bus, args, cfg)
    except BaseException:
        bus.close()
        raise
    on_stop_signal(actor.stop)
    task = asyncio.get_running_loop().create_task(actor.run())
    started = asyncio.get_running_loop().create_task(actor.started.wait())
    heartbeat = None
    try:
        await asyncio.wait({task, started}, return_when=asyncio.FIRST_COMPLETED)
        if started.done():
            print(f"agora agent {args.kind} {actor.id}: running (mission {cfg.mission}{_settings(args, cfg)})",
                  file=sys.stderr, flush=True)
            if args.heartbeat > 0:
                heartbeat = asyncio.get_running_loop().create_task(_heartbeat(actor, args.heartbeat))
        await task
    except Exception as exc:  # noqa: BLE001 - reported once, as the daemon's exit status
        print(f"agora agent {args.kind} {actor.id}: failed: {exc}", file=sys.stderr, flush=True)
        return 1
    finally:
        started.cancel()
        if heartbeat is not None:
            heartbeat.cancel()
        recording = getattr(actor, "recording", None)
        if recording is not None:
            recording.close()
    if actor.failure is not None:
        print(f"agora agent {args.kind} {actor.id}: failed: {actor.failure!r}", file=sys.stderr)
        return 1
    return 0


def run_router(args: argparse.Namespace) -> int:
    """A router-mode session (there is no separate router package); stops on SIGINT/SIGTERM."""
    import zenoh

    from agora.agents.runtime.bus import zenoh_reason

    conf = zenoh_config(args)
    conf.insert_json5("mode", '"router"')
    try:
        session = zenoh.open(conf)
    except zenoh.ZError as exc:  # a port taken, a certificate unreadable: one line, not a traceback
        print(f"agora router: cannot open: {zenoh_reason(exc)}", file=sys.stderr, flush=True)
        return 1
    with session:
        asyncio.run(until_stop_signal(lambda: print(f"agora router {session.zid()}: running", file=sys.stderr,
                                                    flush=True)))
    return 0
