"""The behaviour plug-in interface and its registry (2.2.2, fig. 2.1).

A behaviour implements ``calculate_profit`` (pure: one serialisable request in,
one reply out, so a worker can run it), ``adopt``, ``check_state``,
``next_move`` (the thesis's implementBehaviour), ``handle_success`` and
``handle_failure``. High-level behaviours are adopted for profit, one at a
time; low-level ones are pushed above them out of necessity (``triggered``).
The registry refuses duplicate names and also discovers behaviours from the
entry-point group ``agora.behaviours``.
"""

from __future__ import annotations

import enum
from collections.abc import Callable, MutableMapping
from dataclasses import dataclass, field
from importlib import metadata
from typing import Any, ClassVar, Generic, Literal, TypeVar, cast, overload

import numpy as np

from agora.robot_core.geometry import Pose
from agora.robot_core.local_map import LocalMap
from agora.robot_core.motion import MotionParams, Move
from agora.schemas import defaults
from agora.schemas.coalition import Coalition, CoalitionRegion
from agora.schemas.mapping import WideAreaGrid
from agora.schemas.robot import RobotSighting, RobotState
from agora.schemas.compute import Economy, NavigationData, PlannerName, ProfitData, ProfitReply, ProfitRequest
from agora.robot_core.wire import pose_data

ENTRY_POINT_GROUP = "agora.behaviours"


class Outcome(enum.Enum):
    """What check_state found."""

    CONTINUE = "continue"
    SUCCESS = "success"
    FAILURE = "failure"
    REQUIRE = "require"
    """Another behaviour must run first (pushed above this one, fig. 2.2 requireOtherBehaviour)."""


class StackOp(enum.Enum):
    """What to do with the stack after success or failure (fig. 2.2)."""

    POP = "pop"
    CLEAR = "clear"


@dataclass(frozen=True)
class Check:
    """Outcome of check_state with a message for the log."""

    outcome: Outcome
    message: str = ""
    require: str = ""
    """With REQUIRE: the behaviour to push."""
    navigation: NavigationData | None = None
    """With REQUIRE: where the pushed behaviour should take the robot."""


CONTINUE = Check(Outcome.CONTINUE)
T = TypeVar("T")
D = TypeVar("D")
S = TypeVar("S", bound="BehaviourState")


class MemoryKey(str, Generic[T]):
    """A key of ``RobotContext.memory`` with the type of what is kept under it.

    Each key is defined in the module of the behaviour that writes it (others may read it); the key is
    the string itself, so ``memory[KEY]`` works as with any string key.
    """

    @overload
    def get(self, memory: MutableMapping[str, Any], default: T) -> T: ...

    @overload
    def get(self, memory: MutableMapping[str, Any], default: D) -> T | D: ...

    def get(self, memory: MutableMapping[str, Any], default: Any) -> Any:
        return memory.get(self, default)

    def setdefault(self, memory: MutableMapping[str, Any], default: T) -> T:
        return cast(T, memory.setdefault(self, default))

    def set(self, memory: MutableMapping[str, Any], value: T) -> None:
        memory[self] = value

    def pop(self, memory: MutableMapping[str, Any], default: T) -> T:
        return cast(T, memory.pop(self, default))


LEAVE_KEY: MemoryKey[str] = MemoryKey("collaboration.leave")
"""Where a behaviour (SUPERVISION, CLOSE_LOOP) names the coalition it asks the robot to leave (3.2.1); the
robot reads and clears it."""


@dataclass
class BehaviourState:
    """One adoption's own state. A behaviour with state subclasses it (a dataclass of typed fields) and names
    the subclass as its ``State``; ``adopt`` puts a fresh one on each stack entry."""


@dataclass
class StackEntry:
    """One adopted behaviour on the behaviour stack."""

    name: str
    adopted_tick: int
    profit: ProfitData = field(default_factory=ProfitData)
    navigation: NavigationData = field(default_factory=NavigationData)
    target: tuple[int, int] | None = None
    local_index: tuple[int, int] | None = None
    state: BehaviourState = field(default_factory=BehaviourState)
    """The behaviour's own state for this adoption (its ``State``)."""
    plan_m: list[tuple[float, float]] = field(default_factory=list)
    """The path the behaviour is driving [m], from the robot's position (reported as ``RobotState.plan_m``)."""
    interruptions: int = 0
    """Times a triggered low-level behaviour was pushed above this one (the control counts them)."""

    def state_as(self, kind: type[S]) -> S:
        """The entry's state, as the behaviour's own ``State`` class (a TypeError if it is another's)."""
        if type(self.state) is BehaviourState:  # made without the behaviour's adopt: a fresh state of its kind
            self.state = kind()
        if not isinstance(self.state, kind):
            raise TypeError(f"{self.name} entry holds {type(self.state).__name__}, not {kind.__name__}")
        return self.state


class Handlers:
    """Event handlers that behaviours register with the behaviour control (4.2.5).

    A handler returns True when it is done and should be removed.
    """

    def __init__(self) -> None:
        self._handlers: dict[str, list[Callable[..., bool]]] = {}

    def register(self, event: str, handler: Callable[..., bool]) -> None:
        self._handlers.setdefault(event, []).append(handler)

    def emit(self, event: str, *args: Any) -> None:
        keep = []
        for handler in self._handlers.get(event, []):
            if not handler(*args):
                keep.append(handler)
        self._handlers[event] = keep

    def count(self, event: str) -> int:
        return len(self._handlers.get(event, []))


@dataclass
class RobotContext:
    """A snapshot of what the robot knows this iteration; behaviours read only this."""

    rid: str
    tick: int
    pose: Pose
    cov_xy_m2: np.ndarray
    error_cells2: float
    battery: float
    local_map: LocalMap
    motion: MotionParams
    robot_toml: str
    economy: Economy
    others_m: list[tuple[str, float, float]] = field(default_factory=list)
    standing: frozenset[str] = frozenset()
    """Other robots that stand still: stopped for good, or a supervisor at its post (5.2.2)."""
    contact: bool = False
    explored_threshold: float = defaults.EXPLORED_THRESHOLD
    planner: PlannerName = defaults.PLANNER
    """Planner that drives to exploration targets: 'simple', 'accurate' or 'hill_climbing' (4.2.4)."""
    estimate_planner: PlannerName = defaults.PLANNER
    """Planner whose plans value the targets when choosing one (the thesis: the accurate one)."""
    view_leeway_m: float = defaults.VIEW_LEEWAY_M
    """How close the view centre must come to a local-area target's centre [m] (4.2.4)."""
    memory: dict[str, Any] = field(default_factory=dict)
    """Behaviours' notes that outlive a stack entry; owned by the robot, kept across iterations."""
    moves: int = 0
    """Moves made so far."""
    wide_area: WideAreaGrid | None = None
    """The aggregator's wide-area grid, when a behaviour needs it."""
    handlers: Handlers = field(default_factory=Handlers)
    """Event handlers (profit_allocated, local_map_changed); owned by the robot."""
    nav_map: LocalMap | None = None
    """A wider map around the robot (its neighbourhood from the aggregator, with its own data on top)
    for planning paths beyond the local map (FOLLOW_PATH); None when the robot has none."""
    outbox: list[tuple[str, Any]] = field(default_factory=list)
    """(key, message) the robot sends for its behaviours after acting (behaviours do no I/O)."""
    coalition: Coalition | None = None
    """Collaboration (5.2.2): the coalition this robot is in, as the arbiter committed it."""
    taken_areas: list[CoalitionRegion] = field(default_factory=list)
    """Collaboration: the supervision areas of every coalition the arbiter committed."""
    supervisor_state: RobotState | None = None
    """An explorer's supervisor as it last reported itself (pose, covariance, is_at_destination)."""
    sightings: list[RobotSighting] = field(default_factory=list)
    """Other robots the camera showed this iteration (5.2.1)."""
    trail_poses: np.ndarray | None = None
    """(N,3) estimated poses of the scans since the last known pose (the path a loop close adjusts)."""
    trail_covs: np.ndarray | None = None
    """(N,2,2) their location covariances [m^2]."""
    trail_cells: np.ndarray | None = None
    """(N,) cells each of those scans mapped."""
    loop_closes: list[tuple[str, list[tuple[RobotSighting, Pose]]]] = field(default_factory=list)
    """(supervisor, views) the robot is to close its loop on after deciding (CLOSE_LOOP, 5.2.3); each
    view a sighting of the supervisor and the robot's estimated pose when it was taken."""
    at_destination: bool = False
    """Set by a behaviour standing at its destination (RobotState.is_at_destination)."""

    @property
    def role(self) -> str:
        """'supervisor', 'explorer' or '' (not in a coalition)."""
        if self.coalition is None:
            return ""
        return "supervisor" if self.coalition.supervisor == self.rid else "explorer"

    def profit_request(self, behaviour: str) -> ProfitRequest:
        """The serialisable input of calculate_profit (4.2.2)."""
        g = self.local_map.geometry
        return ProfitRequest(
            behaviour=behaviour, rid=self.rid,
            pose=pose_data(self.pose), cov_xy_m2=np.asarray(self.cov_xy_m2, dtype=np.float64),
            battery=float(min(max(self.battery, 0.0), 1.0)),
            local_index=(self.local_map.index[0], self.local_map.index[1]),
            local_cells=self.local_map.grid, robot_toml=self.robot_toml,
            others_m=[(x, y) for _, x, y in self.others_m], economy=self.economy,
            geometry=(g.env_cells, g.local_cells, g.step_cells, g.target_cells, g.cell_m),
            explored_threshold=self.explored_threshold, planner=self.planner,
            estimate_planner=self.estimate_planner, view_leeway_m=self.view_leeway_m,
            **self._coalition_fields(),
        )

    def _coalition_fields(self) -> dict[str, Any]:
        """An explorer's coalition, its supervisor and the path a loop close would adjust."""
        if self.role != "explorer" or self.coalition is None:
            return {}
        region = self.coalition.region
        side_m = region.side_cells * self.local_map.geometry.cell_m
        fields: dict[str, Any] = {"supervisor": self.coalition.supervisor,
                                  "loop_share": float(self.coalition.shares.get(self.rid, 0.0)),
                                  "region": (region.centre_x_m, region.centre_y_m, side_m)}
        if self.supervisor_state is not None:
            fields.update(supervisor_pose=self.supervisor_state.pose,
                          supervisor_cov_xy_m2=np.asarray(self.supervisor_state.cov_xy_m2, dtype=np.float64),
                          supervisor_ready=bool(self.supervisor_state.is_at_destination))
        if self.trail_poses is not None:
            fields.update(trail_poses=self.trail_poses, trail_covs=self.trail_covs, trail_cells=self.trail_cells)
        return fields



class Behaviour:
    """Base class: a behaviour that does nothing and never ends."""

    name: ClassVar[str] = ""
    level: ClassVar[Literal["high", "low"]] = "high"
    profit_centric: ClassVar[bool] = False
    """True if adopted for profit (it answers calculate_profit)."""
    handles_contact: ClassVar[bool] = False
    """True if a bump does not end it: it sees ``ctx.contact`` in check_state and replans itself."""
    State: ClassVar[type[BehaviourState]] = BehaviourState
    """The dataclass of one adoption's state (``StackEntry.state``)."""

    def profit_request(self, ctx: RobotContext) -> ProfitRequest:
        """The serialisable input of this behaviour's calculate_profit."""
        return ctx.profit_request(self.name)

    def calculate_profit(self, request: ProfitRequest) -> ProfitReply:
        """Pure: the best option and its utility. Non-profit-centric behaviours earn nothing."""
        return ProfitReply(behaviour=self.name, utility=0.0)

    def adopt(self, ctx: RobotContext, reply: ProfitReply | None) -> StackEntry:
        """The state to push when this behaviour is adopted."""
        index = (int(ctx.local_map.index[0]), int(ctx.local_map.index[1]))
        entry = StackEntry(name=self.name, adopted_tick=ctx.tick, local_index=index, state=self.State())
        if reply is not None:
            entry.profit, entry.navigation, entry.target = reply.profit, reply.navigation, reply.target
        return entry

    def triggered(self, ctx: RobotContext) -> bool:
        """Low-level behaviours: must this behaviour take over now?"""
        return False

    def check_state(self, ctx: RobotContext, entry: StackEntry) -> Check:
        return CONTINUE

    def next_move(self, ctx: RobotContext, entry: StackEntry) -> Move | None:
        """The move to make this iteration (implementBehaviour), or None to stay."""
        return None

    def handle_success(self, ctx: RobotContext, entry: StackEntry) -> StackOp:
        return StackOp.POP

    def handle_failure(self, ctx: RobotContext, entry: StackEntry) -> StackOp:
        return StackOp.POP


class BehaviourRegistry:
    """Behaviour classes by name; duplicate names are refused."""

    def __init__(self) -> None:
        self._classes: dict[str, type[Behaviour]] = {}

    def register(self, cls: type[Behaviour]) -> type[Behaviour]:
        if not cls.name:
            raise ValueError(f"{cls.__name__} has no behaviour name")
        existing = self._classes.get(cls.name)
        if existing is not None and existing is not cls:
            raise ValueError(f"behaviour {cls.name!r} is already registered by {existing.__module__}")
        self._classes[cls.name] = cls
        return cls

    def discover(self, group: str = ENTRY_POINT_GROUP) -> list[str]:
        """Register the behaviours that installed packages advertise; returns their names."""
        found = []
        for entry_point in metadata.entry_points(group=group):
            cls = entry_point.load()
            if not (isinstance(cls, type) and issubclass(cls, Behaviour)):
                raise ValueError(f"entry point {entry_point.name!r} is not a Behaviour subclass")
            self.register(cls)
            found.append(cls.name)
        return found

    def names(self) -> list[str]:
        return sorted(self._classes)

    def create(self, name: str) -> Behaviour:
        try:
            return self._classes[name]()
        except KeyError:
            raise ValueError(f"unknown behaviour {name!r}; known: {self.names()}") from None
