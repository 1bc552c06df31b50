"""Each actor of a mission as its MissionConfig defines it (4.2.1, 5.2): one place for ``agora run`` (every
actor in one process) and ``agora agent`` (each a daemon), so a distributed mission runs with the settings
the same mission in one process would.

A daemon reads the mission file given to every daemon of a deployment and builds its actor here; nothing
about the mission (market constants, planner, mode, routes, explorers, robot file, floor and so the cell
size) is retyped per daemon.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from agora.deploy.mission_config import STARTS, ConfigError, MissionConfig
from agora.schemas import defaults

if TYPE_CHECKING:
    from agora.agents.aggregator.store import MapStore
    from agora.agents.robot import RobotConfig
    from agora.robot_core.local_map import MapGeometry
    from agora.sim.floors import Floor
    from agora.sim.world import WorldState


def mission_floor(cfg: MissionConfig) -> Floor:
    """The floor the mission explores: its generator (seeded by the mission's seed) or its image file."""
    from agora.sim.floors import floor_from_spec

    return floor_from_spec(cfg.floor, np.random.default_rng(cfg.seed))


def map_geometry(floor: Floor) -> MapGeometry:
    """The maps' sizes for a floor: its side and cell size, the thesis's local maps and targets (2.2.4)."""
    from agora.robot_core.local_map import MapGeometry

    return MapGeometry(env_cells=floor.size_cells, cell_m=floor.cell_m)


def robot_ids(cfg: MissionConfig) -> list[str]:
    return [f"r{i + 1}" for i in range(cfg.robots)]


def world_state(cfg: MissionConfig, floor: Floor, *, kind: type[WorldState] | None = None) -> WorldState:
    """The simulated world hosting the mission's robots r1..rN, with their start layout and sensor.

    ``kind``: a WorldState subclass (``agora run`` scores camera frames with one)."""
    from agora.robot_core.loop_params import parse_relative_cov
    from agora.robot_core.motion import parse_robot_file
    from agora.sim.world import WorldState

    assert cfg.robot_file is not None  # always a path once the configuration is made
    robot_toml = cfg.robot_file.read_text(encoding="utf-8")
    motion = parse_robot_file(robot_toml, source=str(cfg.robot_file))
    # Robots see each other (5.2.1) only where it matters: closing loops on a supervisor.
    relative_cov = parse_relative_cov(robot_toml) if cfg.mode == "collaboration" else None
    return (kind or WorldState).create(floor, motion, robot_ids(cfg), seed=cfg.seed, sensor=cfg.sensor,
                                       together_m=STARTS[cfg.start], relative_cov_m2=relative_cov)


def aggregator_store(cfg: MissionConfig, floor: Floor) -> MapStore:
    """The Map Aggregator's store for the mission's floor, with the physical limits of its robot file (what
    the robots' cameras can reach, issue 26)."""
    from agora.agents.aggregator.physics import Limits
    from agora.agents.aggregator.store import MapStore
    from agora.robot_core.motion import parse_robot_file

    assert cfg.robot_file is not None
    motion = parse_robot_file(cfg.robot_file.read_text(encoding="utf-8"), source=str(cfg.robot_file))
    return MapStore(map_geometry(floor), cfg.economy, limits=Limits.of_robot(motion, cell_m=floor.cell_m))


def robot_behaviours(cfg: MissionConfig) -> tuple[str, ...]:
    """The behaviours every robot has: the mission's, and chapter 5's in collaboration."""
    from agora.agents.robot.collaboration import COLLABORATION_BEHAVIOURS

    return cfg.behaviours + (COLLABORATION_BEHAVIOURS if cfg.mode == "collaboration" else ())


def daemon_obstacle_model(cfg: MissionConfig) -> str:
    """The obstacle model a robot daemon loads ("" for the ideal sensor); a daemon trains none."""
    if cfg.sensor != "camera":
        return ""
    if cfg.vision_training_frames:
        raise ConfigError("vision_training_frames: a robot daemon does not train an obstacle model; train one "
                          "with `agora vision train` and name it as obstacle_model", field="vision_training_frames")
    return str(cfg.robots_model)


def robot_config(cfg: MissionConfig, rid: str, *, lockstep: bool, obstacle_model: str, incarnation: int = 0,
                 period_s: float = defaults.PERIOD_S) -> RobotConfig:
    """Robot ``rid``'s configuration: every setting from the mission.

    ``incarnation`` 0 draws one at start (a daemon may be restarted at any time); a lockstep mission passes one
    derived from its seed. ``period_s``: a free-running robot's time between iterations."""
    from agora.agents.robot import RobotConfig

    assert cfg.robot_file is not None
    return RobotConfig(rid=rid, robot_toml=cfg.robot_file.read_text(encoding="utf-8"), economy=cfg.economy,
                       lockstep=lockstep, period_s=period_s, use_workers=cfg.workers > 0, planner=cfg.planner,
                       estimate_planner=cfg.estimate_planner or cfg.planner, idle_limit=cfg.idle_limit,
                       behaviours=robot_behaviours(cfg), view_leeway_m=cfg.view_leeway_m, mode=cfg.mode,
                       routes=cfg.routes, explorers=cfg.explorers, obstacle_model=obstacle_model,
                       incarnation=incarnation,
                       robot_model=str(cfg.robot_model_file) if cfg.detects_robots else "")
