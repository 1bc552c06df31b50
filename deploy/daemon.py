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

    from agora.agents.runtime.actor import Actor
    from agora.agents.runtime.bus import Bus

log = logging.getLogger(__name__)


def _world(bus: Bus, args: argparse.Namespace) -> Actor:
    import numpy as np

    from agora.robot_core.motion import default_robot_file, load_robot_file
    from agora.sim.floors import floor_from_spec
    from agora.sim.world import WorldActor, WorldState

    floor = floor_from_spec(args.floor, np.random.default_rng(args.seed))
    robots = [f"r{i + 1}" for i in range(args.robots)]
    state = WorldState.create(floor, load_robot_file(default_robot_file()), robots, seed=args.seed,
                              sensor=args.sensor)
    return WorldActor(bus, state, lockstep=False)


def _aggregator(bus: Bus, args: argparse.Namespace) -> Actor:
    from agora.agents.aggregator.actor import MapAggregator
    from agora.agents.aggregator.journal import Journal
    from agora.agents.aggregator.store import MapStore
    from agora.robot_core.local_map import MapGeometry
    from agora.schemas.compute import Economy

    store = MapStore(MapGeometry(env_cells=args.env_cells), Economy(emax=args.emax))
    journal = Journal(args.journal) if args.journal else None
    return MapAggregator(bus, store, lockstep=False, journal=journal)


def _arbiter(bus: Bus, args: argparse.Namespace) -> Actor:
    from agora.agents.arbiter.actor import CoalitionArbiter
    from agora.schemas.compute import Economy

    return CoalitionArbiter(bus, economy=Economy(emax=args.emax), lockstep=False,
                            actor_id=args.id or "coalition-arbiter", tick_period_s=args.period)


def _worker(bus: Bus, args: argparse.Namespace) -> Actor:
    from agora.agents.worker import Worker

    return Worker(bus, args.id or "w1")


def _robot(bus: Bus, args: argparse.Namespace) -> Actor:
    from agora.agents.robot import RobotActor, RobotConfig
    from agora.drivers.sim_driver import SimDriver
    from agora.robot_core.motion import default_robot_file
    from agora.schemas.compute import Economy

    rid = args.id or "r1"
    config = RobotConfig(rid=rid, robot_toml=default_robot_file().read_text(encoding="utf-8"),
                         economy=Economy(emax=args.emax), lockstep=False, period_s=args.period,
                         obstacle_model=str(args.obstacle_model), routes=args.routes)
    return RobotActor(bus, SimDriver(bus, rid), config)


def _recorder(bus: Bus, args: argparse.Namespace) -> Actor:
    from agora.agents.recorder import Recorder
    from agora.agents.recording import RecordingTarget, open_recording

    recording = open_recording(RecordingTarget(save_path=args.save, live=args.save is None, web_port=0,
                                               grpc_port=0), recording_id=f"{args.mission}-live")
    if recording.live_url:
        print(f"live viewer: {recording.live_url}", file=sys.stderr, flush=True)
    recorder = Recorder(bus, recording, env_cells=args.env_cells, cell_m=0.02, map_every=0)
    recorder.every(2.0, lambda: recorder.log_map(recorder.last_tick))
    return recorder


AGENT_KINDS = {"world": _world, "map-aggregator": _aggregator, "coalition-arbiter": _arbiter, "worker": _worker,
               "robot": _robot, "recorder": _recorder}


def zenoh_config(args: argparse.Namespace) -> zenoh.Config:
    """The session's configuration from the Zenoh flags; ValueError in one line if Zenoh refuses them."""
    import zenoh

    try:
        return config_from_args(args)
    except zenoh.ZError as exc:
        found = re.search(r'msg: "(.*?)(?: at /[^"]*)?"', str(exc))
        raise ValueError(f"the Zenoh flags are refused: {found.group(1) if found else str(exc).splitlines()[0]}") \
            from None


def check_agent_args(args: argparse.Namespace) -> None:
    """What argparse cannot check, before a session opens: ValueError (or JournalDamaged) naming the flag."""
    if args.kind == "map-aggregator":
        from agora.robot_core.local_map import MapGeometry

        try:
            MapGeometry(env_cells=args.env_cells)
        except ValueError as exc:
            raise ValueError(f"--env-cells: {exc}") from None
        if args.journal:
            from agora.agents.aggregator.journal import Journal

            Journal(args.journal).check()  # a damaged journal: the aggregator does not start
    if args.kind == "world":
        from agora.sim.floors import floor_generator_names

        if args.floor not in floor_generator_names() and not Path(args.floor).is_file():
            raise ValueError(f"--floor: {args.floor!r} is neither a generated floor "
                             f"({', '.join(floor_generator_names())}) nor an image file")
    if args.kind == "robot" and not args.obstacle_model.is_file():
        raise ValueError(f"--obstacle-model: {args.obstacle_model} is not a file")
    if args.kind == "recorder" and args.save is not None and not args.save.parent.is_dir():
        raise ValueError(f"--save: the folder {args.save.parent} does not exist")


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


async def _heartbeat(actor: Actor, period_s: float) -> None:
    from agora.deploy.status import heartbeat_line

    while await actor.sleep(period_s):
        print(heartbeat_line(actor.stats()), file=sys.stderr, flush=True)


async def run_agent(args: argparse.Namespace) -> int:
    """Run one actor until a signal or a failure; 0 on a clean stop.

    Its flags are checked first (:func:`check_agent_args`): a bad one raises before any session opens.
    While no router answers, the session is tried again with backoff.
    """
    check_agent_args(args)
    conf = zenoh_config(args)
    what = f"agora agent {args.kind} {args.id or ''}".rstrip()
    bus = await open_bus_retrying(conf, mission=args.mission, name=f"{args.kind}/{args.id or ''}", what=what)
    if bus is None:
        return EXIT_INTERRUPTED
    try:
        actor = AGENT_KINDS[args.kind](bus, args)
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
            print(f"agora agent {args.kind} {actor.id}: running (mission {args.mission})", file=sys.stderr,
                  flush=True)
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
