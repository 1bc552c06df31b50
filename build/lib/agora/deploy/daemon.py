"""``agora agent KIND`` and ``agora router``: actors as daemons across machines.

Each daemon opens one Zenoh session from the shared flags (``--config``,
``--mode``, ``--connect``, ``--listen``, ``--cfg``), runs its actor free (no
lockstep clock: real robots run free, as in the thesis) and stops cleanly on
SIGINT or SIGTERM, closing its session on every exit path.
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import sys

import numpy as np
import zenoh

from agora.agents.runtime.actor import Actor
from agora.agents.runtime.bus import Bus
from agora.agents.runtime.signals import on_stop_signal, until_stop_signal
from agora.agents.runtime.zenoh_config import config_from_args

log = logging.getLogger(__name__)


def _world(bus: Bus, args: argparse.Namespace) -> Actor:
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


async def run_agent(args: argparse.Namespace) -> int:
    """Run one actor until a signal or a failure; 0 on a clean stop."""
    bus = Bus.open(config_from_args(args), mission=args.mission, name=f"{args.kind}/{args.id or ''}")
    try:
        actor = AGENT_KINDS[args.kind](bus, args)
    except BaseException:
        bus.close()
        raise
    on_stop_signal(actor.stop)
    task = asyncio.get_running_loop().create_task(actor.run())
    started = asyncio.get_running_loop().create_task(actor.started.wait())
    try:
        await asyncio.wait({task, started}, return_when=asyncio.FIRST_COMPLETED)
        if started.done():
            print(f"agora agent {args.kind} {actor.id}: running (mission {args.mission})", file=sys.stderr,
                  flush=True)
        await task
    except Exception as exc:  # noqa: BLE001 - reported once, as the daemon's exit status
        print(f"agora agent {args.kind} {actor.id}: failed: {exc}", file=sys.stderr, flush=True)
        return 1
    finally:
        started.cancel()
        recording = getattr(actor, "recording", None)
        if recording is not None:
            recording.close()
    if actor.failure is not None:
        print(f"agora agent {args.kind} {actor.id}: failed: {actor.failure!r}", file=sys.stderr)
        return 1
    return 0


def run_router(args: argparse.Namespace) -> int:
    """A router-mode session (there is no separate router package); stops on SIGINT/SIGTERM."""
    conf = config_from_args(args)
    conf.insert_json5("mode", '"router"')
    with zenoh.open(conf) as session:
        asyncio.run(until_stop_signal(lambda: print(f"agora router {session.zid()}: running", file=sys.stderr,
                                                    flush=True)))
    return 0
