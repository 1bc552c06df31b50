"""A whole simulated mission in one process, on the embedded default.

A router-mode Zenoh session listens on a free loopback port inside this
process (multicast off, nothing leaves the machine); every actor (world,
aggregator, workers, robots, recorder, conductor) opens its own client session
to it, exactly as it would across machines. The conductor runs the lockstep
clock; the outcome is written to ``metrics.json`` and ``recording.rrd``.
"""

from __future__ import annotations

import asyncio
import dataclasses
import functools
import json
import logging
import math
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from agora.agents.runtime.ports import free_loopback_endpoint
from agora.agents.aggregator.actor import MapAggregator
from agora.agents.aggregator.journal import Journal, JournalDamaged
from agora.agents.arbiter.actor import CoalitionArbiter
from agora.agents.recorder import Recorder
from agora.agents.recording import (
    Recording,
    RecordingTarget,
    open_recording,
)
from agora.agents.robot import RobotActor
from agora.agents.runtime.actor import Actor
from agora.agents.runtime.bus import Bus
from agora.agents.runtime.zenoh_config import client_config, router_config
from agora.agents.worker import Worker
from agora.deploy.map_export import map_picture, write_map_server, write_picture
from agora.deploy.mission_actors import aggregator_store, mission_floor, robot_config
from agora.deploy.mission_actors import robot_ids as mission_robot_ids
from agora.deploy.mission_actors import world_state as world_state_for
from agora.deploy.mission_config import MissionConfig, file_digests
from agora.deploy.vision import environment_model
from agora.deploy.vision_data import save_model
from agora.deploy.vision_metrics import ScoredWorld, score_frames
from agora.drivers.sim_driver import SimDriver
from agora.robot_core.behaviours.local_area_exploration import TARGET_LOG_KEY
from agora.robot_core.behaviours.wide_area_exploration import STATS_KEY as WIDE_LOG_KEY
from agora.robot_core.geometry import wrap_angle
from agora.sim.conductor import Conductor, MissionOutcome, MissionStalled
from agora.sim.metrics import loop_close_path_errors, path_overlap
from agora.sim.world import WorldActor, WorldState, true_paths

log = logging.getLogger(__name__)
MIN_CLASSIFIED_SHARE = 0.2
"""An environment's model classifying less of its held-out views than this is reported as weak."""
SERIES_KEYS = ("tick", "area_mapped", "avg_map_error", "avg_position_error_cells")
"""The curves metrics.json keeps under ``series``: the conductor's figures every ``metrics_every`` ticks."""




@dataclass
class MissionResult:
    config: MissionConfig
    outcome: MissionOutcome
    report: dict[str, Any]
    live_url: str | None = None
    robot_logs: dict[str, list[dict[str, Any]]] = field(default_factory=dict)
    """Per robot: the local-area target records (for calibration and the planner report)."""


def write_maps(out: Path, outcome: MissionOutcome, *, origin_m: tuple[float, float]) -> None:
    """The final map as ``map.yaml`` + ``map.pgm`` (map_server) and as a picture, ``map.png``."""
    grid = np.asarray(outcome.global_map)
    truth = outcome.truth
    write_map_server(out / "map.yaml", grid, cell_m=truth.cell_m, origin_m=origin_m)
    ends = {rid: (pose.x_m, pose.y_m) for rid, pose in truth.poses.items()}
    write_picture(out / "map.png", map_picture(grid, cell_m=truth.cell_m, truth_occupied=np.asarray(truth.occupied),
                                               paths_m=true_paths(truth), ends_m=ends))


def build_report(cfg: MissionConfig, outcome: MissionOutcome, robots: list[RobotActor]) -> dict[str, Any]:
    """The contents of metrics.json."""
    m = outcome.metrics
    moves = dict(sorted(outcome.truth.moves.items()))
    steps = [s for r in robots for s in r.step_seconds]
    targets = [t for r in robots for t in r.memory.get(TARGET_LOG_KEY, [])]
    reached = [t for t in targets if t["outcome"] == "success"]
    wide = [t for r in robots for t in r.memory.get(WIDE_LOG_KEY, [])]
    sold = [(r.id, index, fraction) for r in robots for index, fraction in r.sold_maps]
    fractions = [fraction for _, _, fraction in sold]
    loops = [loop for r in robots if r.member is not None for loop in r.member.loops]
    return {
        "area_mapped": m["area_mapped"],
        "avg_map_error": m["avg_map_error"],
        "avg_position_error_cells": m["avg_position_error_cells"],
        "scans_adjusted": int(m.get("scans_adjusted", 0)),
        "loop_closes": len(loops),
        "avg_error_reduction": float(np.mean([lc.error_before_cells2 - lc.error_after_cells2 for lc in loops]))
        if loops else 0.0,
        "scan_error_before_adjustment_m": m.get("scan_error_before_adjustment_m", 0.0),
        "scan_error_adjusted_m": m.get("scan_error_adjusted_m", 0.0),
        **loop_close_path_errors([t for r in robots if r.member is not None for t in r.member.closed_trails],
                                 outcome.truth.scan_poses),
        "occupancy_agreement": m["occupancy_agreement"],
        "mapped_cells": int(m["mapped_cells"]),
        "moves": sum(moves.values()),
        "moves_per_robot": moves,
        "iterations": outcome.ticks,
        "local_maps_submitted": outcome.summary.submissions,
        "local_maps_accepted": outcome.summary.accepted,
        "local_maps_refused": outcome.summary.refused,
        "revenue": dict(sorted(outcome.summary.revenue.items())),
        "map_sha256": outcome.summary.map_sha256,
        "wall_s": outcome.wall_s,
        "ticks_per_s": outcome.ticks / max(sum(outcome.tick_seconds), 1e-9),
        "robot_step_ms_mean": 1000.0 * float(np.mean(steps)) if steps else 0.0,
        "profit_offloaded": sum(r.offloaded for r in robots),
        "profit_local": sum(r.computed_locally for r in robots),
        "stop_reason": outcome.stop_reason,
        "local_area_targets": len(targets),
        "local_area_targets_reached": len(reached),
        "planner_estimated_moves": float(np.mean([t["estimated_moves"] for t in reached])) if reached else 0.0,
        "planner_actual_moves": float(np.mean([t["actual_moves"] for t in reached])) if reached else 0.0,
        "wide_area_targets": len(wide),
        "local_maps": len(fractions),
        "distinct_local_maps": len({(rid, index) for rid, index, _ in sold}),
        "avg_local_map_explored": float(np.mean(fractions)) if fractions else 0.0,
        "path_overlap": path_overlap(outcome.truth.visited),
        "revenue_by_behaviour": _sum_dicts(r.revenue_by_behaviour for r in robots),
        "robots_stopped": {r.id: r.stopped_reason for r in robots if r.stopped_reason},
        "series": {key: [float(h.get(key, 0.0)) for h in outcome.history] for key in SERIES_KEYS},
        "config": cfg.as_dict(),
        "file_sha256": file_digests(cfg),
    }


def _obstacle_model(cfg: MissionConfig) -> tuple[str, dict[str, Any]]:
    """The model file the robots load ("" for the ideal sensor), and how it was trained if for this mission."""
    if cfg.sensor != "camera":
        return "", {}
    if not cfg.vision_training_frames:
        return str(cfg.robots_model), {}
    trained = environment_model(cfg.floor, seed=cfg.seed, frames=cfg.vision_training_frames,
                                robot_file=cfg.robot_file)
    path = cfg.out / "obstacles.msgpack"
    save_model(trained.model, path)
    if trained.calibration is not None:
        scored = sum(trained.calibration.counts.values())
        share = trained.calibration.classified / scored if scored else 0.0
        if share < MIN_CLASSIFIED_SHARE:
            log.warning("the obstacle model trained for this environment classifies only %.1f %% of the cells of "
                        "its held-out views (margin %.2f); the robots will map little: try more "
                        "--vision-training-frames", 100 * share, trained.model.params.confidence)
    return str(path), {"frames": cfg.vision_training_frames, "confidence": trained.model.params.confidence,
                       "held_out": trained.calibration.as_dict() if trained.calibration else {}}


def detection_report(cfg: MissionConfig, world: WorldState, robots: list[RobotActor]) -> dict[str, Any]:
    """metrics.json's ``robot_detection``: where the robots' sightings of each other came from (5.2.1)."""
    finders = [r.finder for r in robots if r.finder is not None]
    errors_m, heading_errors_rad, not_in_view = [], [], 0
    for finder in finders:
        for scan_id, seen in finder.detections:
            truth = world.true_relative.get((scan_id, seen.rid))
            if truth is None:
                not_in_view += 1
                continue
            errors_m.append(math.hypot(seen.x_m - truth.x_m, seen.y_m - truth.y_m))
            heading_errors_rad.append(abs(wrap_angle(seen.theta_rad - truth.theta_rad)))
    return {"robot_model": str(cfg.robot_model_file) if cfg.detects_robots else "",
            "world_sightings": world.sightings_given,
            "truly_in_view": sum(world.in_view.values()),
            "frames_searched": sum(f.searched for f in finders),
            "frames_skipped": sum(f.skipped for f in finders),
            "detections": sum(sum(f.found.values()) for f in finders),
            "detections_not_truly_in_view": not_in_view,
            "searched_truly_in_view": sum((key in world.true_relative) for f in finders for key in f.looked),
            "position_error_m_max": max(errors_m, default=0.0),
            "position_error_m_mean": float(np.mean(errors_m)) if errors_m else 0.0,
            "heading_error_rad_max": max(heading_errors_rad, default=0.0)}


def classification_report(world: ScoredWorld, robots: list[RobotActor]) -> dict[str, Any]:
    """metrics.json's ``classification``: fig. 4.7's counts for the robots' frames, scored against the truth."""
    outcomes, frames = score_frames(world, [c for r in robots for c in r.classified])
    return {"frames_scored": frames, "frames_classified": sum(len(r.classified) for r in robots),
            **outcomes.as_dict()}


def _sum_dicts(dicts: Iterable[dict[str, float]]) -> dict[str, float]:
    total: dict[str, float] = {}
    for d in dicts:
        for key, value in d.items():
            total[key] = total.get(key, 0.0) + value
    return dict(sorted(total.items()))


async def _run_actors(actors: list[Actor], tasks: list[asyncio.Task[None]]) -> None:
    """Start actors and wait until each has declared its keys (or raise if one failed)."""
    loop = asyncio.get_running_loop()
    for actor in actors:
        task = loop.create_task(actor.run(), name=f"{actor.kind}/{actor.id}")
        tasks.append(task)
        started = loop.create_task(actor.started.wait())
        done, _ = await asyncio.wait({started, task}, return_when=asyncio.FIRST_COMPLETED)
        if started not in done:
            started.cancel()
            error = task.exception() if not task.cancelled() else None
            if isinstance(error, JournalDamaged):
                raise error  # one line for the user: the file and the byte offset
            raise MissionStalled(f"actor {task.get_name()} failed to start: {error!r}") from error


def open_mission_recording(cfg: MissionConfig) -> Recording | None:
    """The recording a mission logs to: recording.rrd and/or the live viewer, or None."""
    if not (cfg.record or cfg.live):
        return None
    cfg.out.mkdir(parents=True, exist_ok=True)
    target = RecordingTarget(save_path=cfg.out / "recording.rrd" if cfg.record else None, live=cfg.live,
                             web_port=0, grpc_port=0)
    return open_recording(target, recording_id=f"{cfg.mission}-seed{cfg.seed}")


async def run_mission(cfg: MissionConfig, *, progress: Callable[[int, dict[str, float]], None] | None = None,
                      recording: Recording | None = None, endpoint: str | None = None) -> MissionResult:
    """Run one simulated mission on the embedded default and write its outputs.

    Without ``recording`` the mission opens (and closes) its own as ``cfg`` says;
    a recording passed in stays open, so a live viewer can outlive the mission.
    ``endpoint`` is where the embedded router listens (default: a free loopback
    port), for a client from outside the process to join (bench/flood.py).
    """
    started = time.perf_counter()
    floor = mission_floor(cfg)
    robot_ids = mission_robot_ids(cfg)
    world_state = world_state_for(cfg, floor, kind=ScoredWorld if cfg.sensor == "camera" else None)
    cfg.out.mkdir(parents=True, exist_ok=True)
    obstacle_model, vision_training = _obstacle_model(cfg)
    endpoint = endpoint or free_loopback_endpoint()
    router = zenoh.open(router_config(endpoint))
    buses: list[Bus] = []
    actors: list[Actor] = []
    tasks: list[asyncio.Task[None]] = []
    own_recording = recording is None
    try:
        def bus(name: str) -> Bus:
            b = Bus.open(client_config(endpoint), mission=cfg.mission, name=name)
            buses.append(b)
            return b

        services: list[Actor] = [
            WorldActor(bus("world"), world_state, lockstep=True),
            MapAggregator(bus("map-aggregator"), aggregator_store(cfg, floor), lockstep=True,
                          journal=Journal(cfg.out / "aggregator.journal", fresh=True)),
        ]
        services += [Worker(bus(f"worker/w{i + 1}"), f"w{i + 1}") for i in range(cfg.workers)]
        committers = ["world", "map-aggregator"]
        arbiter: CoalitionArbiter | None = None
        if cfg.mode == "collaboration":
            arbiter = CoalitionArbiter(bus("coalition-arbiter"), economy=cfg.economy, lockstep=True,
                                       cell_m=floor.cell_m)
            services.append(arbiter)
            committers.append(arbiter.id)
        if own_recording:
            recording = open_mission_recording(cfg)
        if recording is not None:  # the ROS 2 bag goes with the recording file
            services.append(Recorder(bus("recorder"), recording, env_cells=floor.size_cells, cell_m=floor.cell_m,
                                     map_every=cfg.map_every, log_scans=cfg.log_scans, origin_m=floor.origin_m,
                                     bag_path=cfg.out / "mission.mcap" if cfg.record else None))
        actors += services
        await _run_actors(services, tasks)
        robots = []
        for number, rid in enumerate(robot_ids):
            robot_bus = bus(rid)
            # In-process lockstep robots are never restarted alone: a run id from the seed keeps the mission
            # reproducible (a daemon draws its own, agents/robot/config.py).
            incarnation = int(np.random.default_rng([cfg.seed, number]).integers(1, 2**63 - 1))
            robots.append(RobotActor(robot_bus, SimDriver(robot_bus, rid),
                                     robot_config(cfg, rid, lockstep=True, obstacle_model=obstacle_model,
                                                  incarnation=incarnation)))
        actors += robots
        await _run_actors(robots, tasks)
        conductor = Conductor(bus("conductor"), robots=robot_ids, steps=cfg.steps,
                              committers=committers, error_scale=cfg.emax,
                              env_cells=floor.size_cells, metrics_every=cfg.metrics_every, progress=progress)
        actors.append(conductor)
        await _run_actors([conductor], tasks)
        outcome = await _await_outcome(conductor, tasks)
        await _finish_recorders(services, outcome)
        report = await _mission_report(cfg, outcome, robots, arbiter=arbiter, world_state=world_state,
                                       obstacle_model=obstacle_model, vision_training=vision_training)
        report["wall_s"] = time.perf_counter() - started
        (cfg.out / "metrics.json").write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
        write_maps(cfg.out, outcome, origin_m=floor.origin_m)
        return MissionResult(config=cfg, outcome=outcome, report=report,
                             live_url=recording.live_url if recording else None,
                             robot_logs={r.id: list(r.memory.get(TARGET_LOG_KEY, [])) for r in robots})
    finally:
        await _stop_actors(actors, tasks)
        for b in buses:
            b.close()  # idempotent; covers actors that never ran
        if own_recording and recording is not None:
            recording.close()
        router.close()


async def _finish_recorders(services: list[Actor], outcome: MissionOutcome) -> None:
    """Each recorder logs the final figures and map, after everything queued before."""
    final_tick = int(outcome.metrics["tick"])
    for recorder in [actor for actor in services if isinstance(actor, Recorder)]:
        await recorder.ask(functools.partial(recorder.finish, final_tick, outcome.metrics), timeout_s=30.0)


async def _mission_report(cfg: MissionConfig, outcome: MissionOutcome, robots: list[RobotActor], *,
                          arbiter: CoalitionArbiter | None, world_state: WorldState, obstacle_model: str,
                          vision_training: dict[str, Any]) -> dict[str, Any]:
    """metrics.json's contents: the report, and what the arbiter, the camera and the detector add."""
    report = build_report(cfg, outcome, robots)
    if arbiter is not None:
        summary = await arbiter.ask(arbiter.summary, timeout_s=10.0)
        report["coalitions"] = dataclasses.asdict(summary)
    if isinstance(world_state, ScoredWorld):
        report["classification"] = classification_report(world_state, robots)
        report["classification"]["obstacle_model"] = obstacle_model
        if vision_training:
            report["classification"]["environment_training"] = vision_training
    if cfg.mode == "collaboration":
        report["robot_detection"] = detection_report(cfg, world_state, robots)
    return report


async def _stop_actors(actors: list[Actor], tasks: list[asyncio.Task[None]]) -> None:
    """Stop every actor, newest first, and wait for their tasks; an actor that failed is logged."""
    for actor in reversed(actors):
        actor.stop()
    if tasks:
        results = await asyncio.gather(*tasks, return_exceptions=True)
        for task, result in zip(tasks, results, strict=True):
            if isinstance(result, BaseException) and not isinstance(result, asyncio.CancelledError):
                log.error("actor %s ended with %r", task.get_name(), result)


async def _await_outcome(conductor: Conductor, tasks: list[asyncio.Task[None]]) -> MissionOutcome:
    """The conductor's outcome, or the failure of any actor that ended early."""
    while True:
        done, _ = await asyncio.wait([conductor.outcome, *[t for t in tasks if not t.done()]],
                                     return_when=asyncio.FIRST_COMPLETED)
        if conductor.outcome.done():
            return conductor.outcome.result()
        for task in done:
            if isinstance(task, asyncio.Task):
                error = task.exception() if not task.cancelled() else None
                raise MissionStalled(f"actor {task.get_name()} stopped during the mission: {error!r}") from error
