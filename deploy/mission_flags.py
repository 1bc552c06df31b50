"""A mission's settings on the command line: one flag per MissionConfig field, shared by ``agora run`` and
``agora agent``.

Every flag is unset (None) unless given, so that a mission file (``agora run --config FILE``, ``agora agent
KIND --mission FILE``) can set the field; a flag given wins over the file. The defaults and the names a flag
accepts are not written here: help text reads them from MissionConfig and :mod:`agora.schemas.defaults` when
it is printed, and MissionConfig checks every value. A bad value is one line naming the flag
(``argument --mode: unknown mode 'swarm'; ...``), exit 2. Importing this module imports no schema.
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path
from typing import TYPE_CHECKING, Any

from agora.deploy.cli_args import integer, mission_default, name, number

if TYPE_CHECKING:
    from agora.deploy.mission_config import MissionConfig

_d = mission_default
FLAGS: dict[str, tuple[str, dict[str, Any]]] = {
    "robots": ("--robots", {"type": integer(), "help": f"number of robots (the world hosts r1..rN) {_d('robots')}"}),
    "mode": ("--mode", {"metavar": "MODE", "help": f"exploration mode: {{shared.MODES}} (5.2) {_d('mode')}"}),
    "floor": ("--floor", {"help": "generated floor name (office, office-large, open), a ROS map_server YAML "
                                  f"or a PNG/PGM path {_d('floor')}"}),
    "seed": ("--seed", {"type": integer(), "help": f"seed of every random choice {_d('seed')}"}),
    "steps": ("--steps", {"type": integer(), "help": f"lockstep iterations {_d('steps')}"}),
    "workers": ("--workers", {"type": integer(), "help": f"compute workers (0: robots compute alone) "
                                                        f"{_d('workers')}"}),
    "emax": ("--emax", {"type": number(), "help": f"maximum error the aggregator pays for [cells^2] {_d('emax')}"}),
    "planner": ("--planner", {"help": f"planner that drives to targets: accurate (4.2.4), hill_climbing or simple "
                                      f"{_d('planner')}"}),
    "out": ("--out", {"type": Path, "help": f"output folder for metrics.json and recording.rrd {_d('out')}"}),
    "sensor": ("--sensor", {"metavar": "SENSOR", "help": f"{{shared.SENSORS}}: ideal footprint scans or rendered "
                                                         f"camera frames the robots classify {_d('sensor')}"}),
    "routes": ("--routes", {"metavar": "ROUTES", "help": f"{{shared.ROUTES}}: wide-area routes over local maps or "
                                                         f"over the shared map's known free terrain {_d('routes')}"}),
    "explorers": ("--explorers", {"type": integer(), "metavar": "N",
                                  "help": f"--mode collaboration: explorers a supervisor takes, as fig. 3.2 "
                                          f"{_d('explorers')}"}),
    "obstacle_model": ("--obstacle-model", {"type": Path, "help": "--sensor camera: the robots' obstacle model file "
                                            "(default: the shipped deploy/models/obstacles.msgpack, trained on many "
                                            "scenes)"}),
    "robot_model": ("--robot-model", {"type": Path, "help": "--sensor camera --mode collaboration: the "
                                      "robot-recognition model explorers find their supervisor in their frames with "
                                      "(default: the shipped deploy/models/robots.msgpack)"}),
    "vision_training_frames": ("--vision-training-frames", {
        "type": integer(), "metavar": "N",
        "help": f"--sensor camera: instead of a model file, first train a model on N labelled views of this "
                f"mission's own floor and scene (e.g. 600; 0: the shipped model) {_d('vision_training_frames')}"}),
}
"""MissionConfig field: (flag, argparse keywords)."""

AGENT_FIELDS = ("robots", "mode", "floor", "seed", "emax", "planner", "sensor", "routes", "explorers",
                "obstacle_model", "robot_model")
"""The fields ``agora agent`` takes as flags (the rest only from ``--mission FILE``)."""
AGENT_RENAMED = {"mode": "--exploration-mode"}
"""``agora agent``'s flags that differ from ``agora run``'s: its ``--mode`` is the Zenoh session's."""
RUN_FIELDS = ("robots", "mode", "floor", "seed", "steps", "workers", "emax", "planner", "out", "sensor", "routes",
              "explorers", "obstacle_model", "robot_model", "vision_training_frames")


def add_mission_flags(parser: argparse.ArgumentParser, fields: tuple[str, ...], *,
                      renamed: dict[str, str] | None = None) -> None:
    """One flag per field (``renamed``: field -> the flag it goes by instead, and its attribute's name)."""
    for field in fields:
        flag, kwargs = FLAGS[field]
        parser.add_argument((renamed or {}).get(field, flag), dest=_dest(field, renamed), **kwargs)


def _dest(field: str, renamed: dict[str, str] | None) -> str:
    flag = (renamed or {}).get(field)
    return flag.lstrip("-").replace("-", "_") if flag else field


def mission_spec(text: str) -> str | Path:
    """An argparse type: a mission file (a path ending in ``.toml``) or a mission name (the key prefix)."""
    if text.endswith(".toml"):
        return Path(text)
    return name(text)


def mission_from_args(args: argparse.Namespace, fields: tuple[str, ...], *, file: Path | None,
                      mission: str | None = None, renamed: dict[str, str] | None = None,
                      **more: Any) -> MissionConfig:
    """The mission a file and the flags ask for: the file's ``[mission]`` table, the flags given over it.

    ``mission``: the mission's name when no file gives it; ``more``: further overrides (not None). Raises
    ConfigError (a ValueError) in one line, naming the flag a bad value came from, else the file and field."""
    from agora.deploy.mission_config import ConfigError, MissionConfig

    given = {field: getattr(args, _dest(field, renamed)) for field in fields
             if getattr(args, _dest(field, renamed), None) is not None}
    overrides = {**given, **{k: v for k, v in more.items() if v is not None}}
    if mission is not None and file is None:
        overrides.setdefault("mission", mission)
    try:
        if file is not None:
            cfg = MissionConfig.from_toml(file, **overrides)
        else:
            cfg = MissionConfig(**overrides)
    except ConfigError as exc:
        if exc.field in given:
            flag = (renamed or {}).get(exc.field, FLAGS[exc.field][0])
            raise ConfigError(f"argument {flag}: {exc}", field=exc.field) from None
        raise
    if not re.fullmatch(r"[A-Za-z0-9_.-]+", cfg.mission):
        raise ConfigError(f"{file}: [mission] mission must be letters, digits, '_', '.' or '-' (a key prefix), "
                          f"got {cfg.mission!r}", field="mission")
    return cfg
