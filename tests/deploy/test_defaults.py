"""One definition of each default (schemas/defaults.py): every place that has a default for a mission setting
agrees with it, and ``agora run``, ``agora agent`` and the robot a daemon builds run the same mission."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from agora.agents.robot import RobotConfig
from agora.deploy.cli import build_parser
from agora.deploy.daemon import mission_config
from agora.deploy.mission_actors import robot_config
from agora.deploy.mission_config import MissionConfig
from agora.deploy.run_command import config_from_args
from agora.robot_core.behaviours.base import RobotContext
from agora.robot_core.local_map import MapGeometry
from agora.schemas import defaults
from agora.schemas.compute import Economy, ProfitRequest

SHARED = {  # field: the one definition
    "planner": defaults.PLANNER, "estimate_planner": defaults.PLANNER,
    "explored_threshold": defaults.EXPLORED_THRESHOLD,
    "view_leeway_m": defaults.VIEW_LEEWAY_M, "idle_limit": defaults.IDLE_LIMIT, "routes": defaults.ROUTE,
    "mode": defaults.MODE, "explorers": defaults.EXPLORERS, "behaviours": defaults.BEHAVIOURS,
    "period_s": defaults.PERIOD_S, "floor": defaults.FLOOR, "sensor": defaults.SENSOR, "mission": defaults.MISSION,
    "km": defaults.KM, "emax": defaults.EMAX, "ke": defaults.KE, "kb": defaults.KB, "kt": defaults.KT,
    "ks": defaults.KS,
}


def _defaults(cls: type) -> dict[str, object]:
    out = {}
    for f in dataclasses.fields(cls):
        if f.default is not dataclasses.MISSING:
            out[f.name] = f.default
        elif f.default_factory is not dataclasses.MISSING:
            out[f.name] = f.default_factory()
    return out


@pytest.mark.parametrize("cls", [MissionConfig, RobotConfig, RobotContext, ProfitRequest, Economy],
                         ids=lambda c: c.__name__)
def test_every_default_of_a_shared_setting_is_the_one_definition(cls):
    found = _defaults(cls)
    shared = {name: value for name, value in SHARED.items() if name in found}
    if cls is MissionConfig:
        shared["estimate_planner"] = ""  # "the same as planner"
    assert shared, f"{cls.__name__} has none of the shared settings"
    assert {name: found[name] for name in shared} == shared


def test_the_default_economy_and_maps_are_the_one_definition():
    assert MissionConfig().economy == Economy() == RobotConfig(rid="r1", robot_toml="").economy
    g = MapGeometry()
    assert (g.env_cells, g.local_cells, g.step_cells, g.target_cells, g.cell_m) == _defaults(ProfitRequest)["geometry"]
    assert (g.env_cells, g.cell_m) == (defaults.ENV_CELLS, defaults.CELL_M)


def test_agora_run_and_agora_agent_with_no_flags_run_the_default_mission():
    parser = build_parser()
    assert config_from_args(parser.parse_args(["run"])) == MissionConfig()
    for kind in ("robot", "world", "map-aggregator", "coalition-arbiter", "recorder", "worker"):
        assert mission_config(parser.parse_args(["agent", kind])) == MissionConfig()


def test_a_daemons_robot_is_the_robot_agora_run_makes(tmp_path):
    path = tmp_path / "lab.toml"
    path.write_text('[mission]\nmission = "lab"\nmode = "collaboration"\nexplorers = 2\nks = 0.3\nke = 4.0\n'
                    'planner = "simple"\nroutes = "terrain"\nemax = 25.0\nidle_limit = 7\n')
    parser = build_parser()
    from_file = mission_config(parser.parse_args(["agent", "robot", "--mission", str(path)]))
    assert from_file == MissionConfig.from_toml(path)
    assert from_file.mission == "lab"
    daemon = robot_config(from_file, "r1", lockstep=False, obstacle_model="")
    # What run_mission builds for the same mission, bar what running free changes.
    in_process = robot_config(MissionConfig.from_toml(path), "r1", lockstep=True, obstacle_model="", incarnation=9)
    assert dataclasses.replace(daemon, lockstep=True, incarnation=9) == in_process
    assert (daemon.mode, daemon.explorers, daemon.planner, daemon.estimate_planner, daemon.routes, daemon.idle_limit) \
        == ("collaboration", 2, "simple", "simple", "terrain", 7)
    assert daemon.economy == Economy(emax=25.0, ks=0.3, ke=4.0)
    assert "SUPERVISION" in daemon.behaviours and "CLOSE_LOOP" in daemon.behaviours
    assert daemon.robot_toml == Path(from_file.robot_file).read_text(encoding="utf-8")


def test_a_flag_given_wins_over_the_mission_file(tmp_path):
    path = tmp_path / "lab.toml"
    path.write_text('[mission]\nmission = "lab"\nemax = 25.0\nmode = "collaboration"\nrobots = 3\n')
    args = build_parser().parse_args(["agent", "world", "--mission", str(path), "--emax", "30",
                                      "--exploration-mode", "independent", "--mode", "client"])
    cfg = mission_config(args)
    assert (cfg.emax, cfg.mode, cfg.robots, cfg.mission) == (30.0, "independent", 3, "lab")


def test_a_mission_name_alone_is_the_default_mission_under_that_name():
    cfg = mission_config(build_parser().parse_args(["agent", "robot", "--mission", "lab"]))
    assert cfg == MissionConfig(mission="lab")


def test_every_shipped_mission_file_is_a_mission_every_daemon_can_read():
    missions = Path(__file__).resolve().parents[2] / "deploy" / "missions"
    shipped = sorted(missions.glob("*.toml"))
    assert {p.name for p in shipped} >= {"default.toml", "lab.toml"}
    parser = build_parser()
    for path in shipped:
        assert mission_config(parser.parse_args(["agent", "robot", "--mission", str(path)])) \
            == MissionConfig.from_toml(path)
