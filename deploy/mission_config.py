"""The definition of a simulated mission: MissionConfig, its defaults and its checks (4.2.1, 4.3).

Light on purpose: checking a configuration imports no simulator, no Zenoh and no
viewer, so ``agora run`` and ``agora sweep`` refuse a bad flag or TOML value in one
line before anything starts. The checks run in order: every field's type
(integers, finite numbers, names, paths), then ranges and choices, then the names
only a registry knows (planners, behaviours, floors, sensors, model files).
Each error names the field and what it expects.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import numbers
import os
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from agora.schemas import defaults

if TYPE_CHECKING:
    from agora.schemas.compute import Economy

MODES = defaults.MODES
"""INDEPENDENT: no explicit cooperation; COLLABORATION: a Coalition Arbiter clears coalition auctions (5.2.2)."""
MIN_TRAINING_FRAMES = 10
STARTS = {"scattered": None, "together": 1.5}
"""Start layouts: how far from the first robot the others may start [m] (None: anywhere)."""
ROUTES = defaults.ROUTES
"""How wide-area exploration routes (MissionConfig.routes)."""
AT_LEAST = {"robots": 1, "steps": 1, "workers": 0, "seed": 0, "idle_limit": 0, "metrics_every": 0, "map_every": 0,
            "vision_training_frames": 0, "km": 0.0, "ke": 0.0, "kb": 0.0, "kt": 0.0, "ks": 0.0}
"""The least value of each bounded number (further bounds are checked by name in ``_check_ranges``)."""


def _default_robot_file() -> Path:
    from agora.robot_core.motion import default_robot_file

    return default_robot_file()


class ConfigError(ValueError):
    """A mission setting that cannot be used; the message names the field and what it expects."""

    def __init__(self, message: str, *, field: str = "") -> None:
        super().__init__(message)
        self.field = field


_EXPECTS = {"int": "an integer", "float": "a finite number", "str": "a string", "bool": "true or false",
            "Path": "a path", "Path | None": "a path", "tuple[str, ...]": "a list of names"}


def _checked(name: str, kind: str, value: Any) -> Any:
    """``value`` as field ``name`` of type ``kind`` holds it; ConfigError if it is not of that type."""
    ok = {"int": lambda v: isinstance(v, numbers.Integral) and not isinstance(v, bool),
          "float": lambda v: isinstance(v, numbers.Real) and not isinstance(v, bool) and math.isfinite(v),
          "str": lambda v: isinstance(v, str),
          "bool": lambda v: isinstance(v, bool),
          "Path": lambda v: isinstance(v, (str, os.PathLike)) and str(v) != "",
          "Path | None": lambda v: v is None or isinstance(v, (str, os.PathLike)),
          "tuple[str, ...]": lambda v: isinstance(v, (list, tuple)) and all(isinstance(x, str) for x in v)}.get(kind)
    if ok is None:  # a field of another type: checked in _check_ranges or _check_names, if at all
        return value
    if not ok(value):
        raise ConfigError(f"{name} must be {_EXPECTS[kind]}, got {value!r}", field=name)
    if kind == "int":
        return int(value)  # numpy integers too
    if kind == "float":
        return float(value)
    if kind == "Path":
        return Path(value)
    if kind == "Path | None":
        return None if value in (None, "") else Path(value)
    if kind == "tuple[str, ...]":
        return tuple(value)
    return value


@dataclass
class MissionConfig:
    """Everything that defines a simulated mission (also the ``[mission]`` table of a TOML file)."""

    robots: int = 4
    mode: str = defaults.MODE
    floor: str = defaults.FLOOR
    seed: int = 0
    steps: int = 300
    workers: int = 1
    emax: float = defaults.EMAX
    km: float = defaults.KM
    ke: float = defaults.KE
    kb: float = defaults.KB
    kt: float = defaults.KT
    ks: float = defaults.KS
    """Share of local-area revenue owed to the wide-area target that led there (4.2.5)."""
    out: Path = Path("runs/latest")
    live: bool = False
    record: bool = True
    robot_file: Path | None = None
    """The robot file (motion model, camera, exploration statistics). None: the shipped one,
    ``deploy/robots/default.toml``; always a path once the configuration is made."""
    mission: str = defaults.MISSION
    """The mission's name: the key prefix ``agora/{mission}`` every actor of it uses."""
    planner: str = defaults.PLANNER
    """Planner that drives to exploration targets: accurate, hill_climbing or simple (4.2.4)."""
    estimate_planner: str = ""
    """Planner whose plans value the targets; empty: the same as ``planner``."""
    behaviours: tuple[str, ...] = defaults.BEHAVIOURS
    """Behaviours every robot has enabled (AVAILABLE always is)."""
    start: str = "scattered"
    """Where robots start: 'scattered' over the floor, or 'together' (deployed within 1.5 m of each other)."""
    view_leeway_m: float = defaults.VIEW_LEEWAY_M
    """How close the view centre must come to a local-area target's centre [m] (4.2.4)."""
    routes: str = defaults.ROUTE
    """How WIDE_AREA_EXPLORATION routes to another local map: "local-maps" (A* over the wide-area grid, 4.2.5)
    or "terrain" (over the shared map's known free ground, so not through walls; ``robot_core.planning.terrain``)."""
    explorers: int = defaults.EXPLORERS
    """In collaboration: explorers a supervisor takes (``Proposal.max_explorers``; fig. 3.2 pairs one). More share
    one standing landmark, so fewer robots stand."""
    idle_limit: int = defaults.IDLE_LIMIT
    """A robot with nothing profitable to do for this many iterations stops (0: never)."""
    metrics_every: int = 25
    map_every: int = 10
    log_scans: bool = True
    sensor: str = defaults.SENSOR
    """What the robots sense: "ideal" footprint scans, or "camera" frames they classify (4.2.3)."""
    obstacle_model: Path | None = None
    """With ``sensor = "camera"``: the robots' obstacle model file (``agora vision train``). None: the shipped
    one, ``deploy/models/obstacles.msgpack`` (trained once on many scenes), unless ``vision_training_frames``."""
    vision_training_frames: int = 0
    """With ``sensor = "camera"`` and no ``obstacle_model``: if > 0, first train a model on this many labelled
    views of the mission's own floor and scene, as the thesis trained on images of the robots' environment
    (4.2.3); 0: use the shipped model."""
    robot_model: Path | None = None
    """With ``sensor = "camera"`` in collaboration mode: the robot-recognition model file the explorers find
    their supervisor in their frames with (``agora vision robots-train``, 5.2.1). None: the shipped one,
    ``deploy/models/robots.msgpack``."""
    robot_detection: bool = True
    """With ``sensor = "camera"`` in collaboration mode: False runs no detector, so no robot sees another
    (for measuring what detection costs)."""


    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            setattr(self, f.name, _checked(f.name, str(f.type), getattr(self, f.name)))
        self._check_ranges()
        if self.robot_file is None:
            self.robot_file = _default_robot_file()
        self._check_names()

    def _check_ranges(self) -> None:
        for name, least in AT_LEAST.items():
            value = getattr(self, name)
            if value < least:
                raise ConfigError(f"{name} must be at least {least}, got {value}" if least
                                  else f"{name} must be 0 or more, got {value}", field=name)
        if self.ks > 1.0:
            raise ConfigError(f"ks must be a share from 0 to 1, got {self.ks}", field="ks")
        if self.emax <= 0:
            raise ConfigError(f"emax must be positive, got {self.emax}", field="emax")
        if not 0.0 < self.view_leeway_m <= 1.0:
            raise ConfigError(f"view_leeway_m must be in (0, 1] m, got {self.view_leeway_m}", field="view_leeway_m")
        if self.routes not in ROUTES:
            raise ConfigError(f"routes must be one of {', '.join(ROUTES)}, got {self.routes!r}", field="routes")
        if self.start not in STARTS:
            raise ConfigError(f"start {self.start!r} is not one of {', '.join(STARTS)}", field="start")
        if self.mode not in MODES:
            raise ConfigError(f"unknown mode {self.mode!r}; available: {', '.join(MODES)}", field="mode")
        if self.vision_training_frames != 0 and self.vision_training_frames < MIN_TRAINING_FRAMES:
            raise ConfigError(f"vision_training_frames must be 0 (the shipped model) or at least "
                              f"{MIN_TRAINING_FRAMES} to train a model for the environment, "
                              f"got {self.vision_training_frames}", field="vision_training_frames")
        if self.vision_training_frames and self.obstacle_model is not None:
            raise ConfigError("give either obstacle_model or vision_training_frames, not both")
        from agora.schemas.coalition import MAX_EXPLORERS  # last: the schemas pull in numpy

        if not 1 <= self.explorers <= MAX_EXPLORERS:
            raise ConfigError(f"explorers must be 1 to {MAX_EXPLORERS}, got {self.explorers}", field="explorers")

    def _check_names(self) -> None:
        """What only the registries know: a clear error now rather than a failing robot later.

        Cheapest import first: each registry is imported only once the checks before it have passed."""
        from agora.sim.floors import floor_generator_names

        if self.floor and self.floor not in floor_generator_names() and not Path(self.floor).is_file():
            raise ConfigError(f"floor {self.floor!r} is neither a registered generator "
                              f"({', '.join(floor_generator_names())}) nor an image file", field="floor")
        assert self.robot_file is not None
        if not self.robot_file.is_file():
            raise ConfigError(f"robot_file {self.robot_file} does not exist", field="robot_file")
        from agora.robot_core.planning.select import planner_for

        for field in ("planner", "estimate_planner"):
            try:
                planner_for(getattr(self, field) or self.planner)
            except ValueError as exc:
                raise ConfigError(f"{field}: {exc}", field=field) from None
        from agora.robot_core.behaviours import default_registry

        unknown = set(self.behaviours) - set(default_registry().names())
        if unknown:
            raise ConfigError(f"unknown behaviours {sorted(unknown)}; known: {default_registry().names()}",
                              field="behaviours")
        if self.sensor not in defaults.SENSORS:
            raise ConfigError(f"sensor must be one of {', '.join(defaults.SENSORS)}, got {self.sensor!r}",
                              field="sensor")
        from agora.deploy.robot_model import load_robot_model
        from agora.deploy.vision_data import load_model

        if self.sensor == "camera" and not self.vision_training_frames:
            load_model(self.robots_model)
        if self.detects_robots:
            load_robot_model(self.robot_model_file)

    @property
    def detects_robots(self) -> bool:
        """Do the robots find each other in their frames (camera, collaboration, detection on)?"""
        return self.sensor == "camera" and self.mode == "collaboration" and self.robot_detection

    @property
    def robot_model_file(self) -> Path:
        """The robot-recognition model the robots load when they detect robots."""
        from agora.deploy.robot_model import SHIPPED_ROBOT_MODEL

        return self.robot_model if self.robot_model is not None else SHIPPED_ROBOT_MODEL

    @property
    def robots_model(self) -> Path:
        """The model file the robots load when none is trained for the mission."""
        from agora.deploy.vision_data import SHIPPED_MODEL

        return self.obstacle_model if self.obstacle_model is not None else SHIPPED_MODEL

    @property
    def economy(self) -> Economy:
        from agora.schemas.compute import Economy

        return Economy(km=self.km, emax=self.emax, ke=self.ke, kb=self.kb, kt=self.kt, ks=self.ks)

    @classmethod
    def from_toml(cls, path: Path, **overrides: Any) -> MissionConfig:
        """Read the ``[mission]`` table of a TOML file; ``overrides`` (not None) win.

        Raises ConfigError for a file that cannot be read or parsed, an unknown key or a value of the wrong
        type, naming the file (and for a value, the key)."""
        try:
            with Path(path).open("rb") as f:
                table = tomllib.load(f).get("mission", {})
        except OSError as exc:
            raise ConfigError(f"--config {path}: cannot read the mission file ({exc.strerror})") from None
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"{path}: not valid TOML: {exc}") from None
        if not isinstance(table, dict):
            raise ConfigError(f"{path}: [mission] must be a table of mission settings")
        hints = {f.name: str(f.type) for f in dataclasses.fields(cls)}
        unknown = set(table) - set(hints)
        if unknown:
            raise ConfigError(f"{path}: unknown [mission] keys {sorted(unknown)}; known: {sorted(hints)}")
        for key, value in table.items():
            try:
                _checked(key, hints[key], value)
            except ConfigError as exc:
                raise ConfigError(f"{path}: [mission] {exc}") from None
        given = {k: v for k, v in overrides.items() if v is not None}
        from_file = set(table) - set(given)
        table.update(given)
        try:
            return cls(**table)
        except ConfigError as exc:
            if exc.field in from_file:
                raise ConfigError(f"{path}: [mission] {exc}", field=exc.field) from None
            raise

    def as_dict(self) -> dict[str, Any]:
        return {k: (str(v) if isinstance(v, Path) else v) for k, v in dataclasses.asdict(self).items()}


FILE_FIELDS = ("robot_file", "obstacle_model", "robot_model")
"""MissionConfig fields that name a file: the file's content is what the mission used, not its path."""


def file_digest(path: str | Path | None) -> str | None:
    """sha256 of a file's content; None for no file or one that cannot be read."""
    if not path:
        return None
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError:
        return None


def file_digests(cfg: MissionConfig) -> dict[str, str]:
    """The digest of each file the configuration names: what ``agora sweep --resume`` compares, wherever the
    files lie now (the checkout a mission ran in may be gone)."""
    digests = {key: file_digest(getattr(cfg, key)) for key in FILE_FIELDS}
    return {key: digest for key, digest in digests.items() if digest is not None}

