"""The robot's settings (RobotConfig) and the constants the robot's parts share."""

from __future__ import annotations

from dataclasses import dataclass, field

from agora.robot_core.behaviours.names import BehaviourName, MissionMode, PlannerName, RouteKind
from agora.schemas import defaults
from agora.schemas.compute import Economy


@dataclass(frozen=True)
class RobotConfig:
    rid: str
    robot_toml: str
    economy: Economy = field(default_factory=Economy)
    behaviours: tuple[str, ...] = tuple(BehaviourName(name) for name in defaults.BEHAVIOURS)
    """The behaviours this robot has: built-in names (:class:`BehaviourName`) or plug-ins' (``agora.behaviours``)."""
    lockstep: bool = True
    period_s: float = defaults.PERIOD_S
    """Free-running: time between iterations."""
    ask_timeout_s: float = 2.0
    compute_timeout_s: float = 10.0
    """How long a live worker may take over one calculate_profit. Long on purpose: a worker that dies or
    loses its link is left when its liveliness token goes (within the lease), so this deadline only
    catches a worker that is alive and stuck; a shorter one makes a merely busy worker's work wasted."""
    use_workers: bool = True
    resend_after_ticks: int = 5
    explored_threshold: float = defaults.EXPLORED_THRESHOLD
    planner: PlannerName = defaults.PLANNER
    estimate_planner: PlannerName = defaults.PLANNER
    idle_limit: int = defaults.IDLE_LIMIT
    """Stop, exhausted, after this many iterations in a row with nothing profitable to do (0: never)."""
    view_leeway_m: float = defaults.VIEW_LEEWAY_M
    """How close the view centre must come to a local-area target's centre [m]."""
    routes: RouteKind = defaults.ROUTE
    """"terrain": wide-area routes follow the aggregator's terrain cells; "local-maps": the wide-area grid's."""
    mode: MissionMode = defaults.MODE
    """'independent' or 'collaboration' (coalitions through the Coalition Arbiter, 5.2.2)."""
    explorers: int = defaults.EXPLORERS
    """In collaboration: how many explorers this robot's proposals take as supervisor (fig. 3.2 pairs one)."""
    obstacle_model: str = ""
    """Obstacle model file (``agora vision train``); needed when the driver delivers camera frames (4.2.3)."""
    incarnation: int = 0
    """The id of this run of the robot, carried by its submissions and state reports so that a restarted robot's
    data is new data, not resends of the last run's. 0: draw one from the operating system's entropy at start
    (what a daemon does, as it may be restarted at any time); a lockstep mission passes one derived from its
    seed so that it reproduces exactly."""
    robot_model: str = ""
    """Robot-recognition model file (``agora vision robots-train``): with camera frames in COLLABORATION mode the
    robot finds its supervisor in its frames itself (5.2.1); empty: it uses the sightings the driver reports."""
