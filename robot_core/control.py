"""Behaviour control: the behaviour stack and its management (2.2.2, fig. 2.2).

One high-level behaviour at a time (AVAILABLE at the bottom); low-level
behaviours are pushed above it when they are triggered and popped when they
finish, resuming what was below. On success or failure the top behaviour
decides whether to pop or to clear the stack back to AVAILABLE. When the robot
is AVAILABLE it evaluates every profit-centric behaviour and adopts the one
with the best utility, if any is positive.

A behaviour that triggered low-level behaviours keep interrupting makes no
headway (a path that leads past a robot into the danger zone again each time
the robot has turned away from it): after ``MAX_INTERRUPTIONS`` it fails, so
that the robot gives up what it was doing and chooses again.

The control layer holds no behaviour-specific logic.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from agora.robot_core.behaviours.base import Behaviour, BehaviourRegistry, Outcome, RobotContext, StackEntry, StackOp
from agora.robot_core.behaviours.names import BehaviourName
from agora.robot_core.motion import Move
from agora.schemas.compute import NavigationData, ProfitReply, ProfitRequest

AVAILABLE = BehaviourName.AVAILABLE
MAX_INTERRUPTIONS = 10
"""Interruptions by triggered low-level behaviours after which a behaviour fails as blocked."""


@dataclass
class Event:
    """Something the control did, for the log and the recorder."""

    tick: int
    kind: str  # adopt | push | success | failure | clear
    behaviour: str
    message: str = ""


@dataclass
class BehaviourControl:
    """The behaviour stack of one robot."""

    registry: BehaviourRegistry
    enabled: list[str]
    stack: list[StackEntry] = field(default_factory=list)
    events: list[Event] = field(default_factory=list)
    _instances: dict[str, Behaviour] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if AVAILABLE not in self.enabled:
            self.enabled = [AVAILABLE, *self.enabled]
        for name in self.enabled:
            self._instances[name] = self.registry.create(name)
        self.stack = [StackEntry(name=AVAILABLE, adopted_tick=0)]

    def behaviour(self, name: str) -> Behaviour:
        return self._instances[name]

    @property
    def top(self) -> StackEntry:
        return self.stack[-1]

    @property
    def current_high_level(self) -> StackEntry:
        for entry in reversed(self.stack):
            if self._instances[entry.name].level == "high":
                return entry
        return self.stack[0]

    def _log(self, ctx: RobotContext, kind: str, name: str, message: str = "") -> None:
        self.events.append(Event(tick=ctx.tick, kind=kind, behaviour=name, message=message))

    def _finish(self, ctx: RobotContext, op: StackOp, kind: str, message: str) -> None:
        entry = self.stack[-1]
        self._log(ctx, kind, entry.name, message)
        if op is StackOp.CLEAR:
            self.stack = [self.stack[0]]
            self._log(ctx, "clear", AVAILABLE)
        elif len(self.stack) > 1:
            self.stack.pop()

    def process(self, ctx: RobotContext) -> None:
        """checkState of the top behaviour, then success / failure / necessary behaviours."""
        if ctx.contact and len(self.stack) > 1 and not self._instances[self.top.name].handles_contact:
            behaviour = self._instances[self.top.name]
            self._finish(ctx, behaviour.handle_failure(ctx, self.top), "failure", "contact")
            ctx.contact = False  # one bump ends one behaviour, not each one adopted after it this iteration
        try:
            self._check_stack(ctx)
        finally:
            # A behaviour that handles bumps has seen this one in its check_state: a second pass in the same
            # iteration (after a re-evaluation) must neither count it again nor fail the behaviour below.
            ctx.contact = False

    def _check_stack(self, ctx: RobotContext) -> None:
        while len(self.stack) > 1:
            entry = self.top
            behaviour = self._instances[entry.name]
            check = behaviour.check_state(ctx, entry)
            if check.outcome is Outcome.SUCCESS:
                self._finish(ctx, behaviour.handle_success(ctx, entry), "success", check.message)
            elif check.outcome is Outcome.FAILURE:
                self._finish(ctx, behaviour.handle_failure(ctx, entry), "failure", check.message)
            elif check.outcome is Outcome.REQUIRE and check.require not in self._instances:
                self._finish(ctx, behaviour.handle_failure(ctx, entry), "failure",
                             f"needs {check.require}, which this robot does not have enabled")
            elif check.outcome is Outcome.REQUIRE:
                pushed = self._instances[check.require].adopt(ctx, None)
                if check.navigation is not None:
                    pushed.navigation = check.navigation
                self.stack.append(pushed)
                self._log(ctx, "push", check.require, check.message)
                break
            else:
                break
        on_stack = {entry.name for entry in self.stack}
        for name in self.enabled:
            behaviour = self._instances[name]
            if behaviour.level == "low" and name not in on_stack and behaviour.triggered(ctx):
                below = self.top
                if len(self.stack) > 1:
                    below.interruptions += 1
                    if below.interruptions > MAX_INTERRUPTIONS:
                        self._finish(ctx, self._instances[below.name].handle_failure(ctx, below), "failure",
                                     f"interrupted by {name} {MAX_INTERRUPTIONS} times: blocked")
                        break
                self.stack.append(behaviour.adopt(ctx, None))
                self._log(ctx, "push", name)
                break

    def reset(self, ctx: RobotContext, reason: str) -> None:
        """Back to AVAILABLE (a coalition formed or ended: re-consider everything, 5.2.2)."""
        if len(self.stack) > 1:
            self.stack = [self.stack[0]]
            self._log(ctx, "clear", AVAILABLE, reason)

    def push(self, ctx: RobotContext, name: str, reason: str = "", *, navigation: NavigationData | None = None
             ) -> None:
        """Adopt ``name`` on top of the stack without evaluation (e.g. SUPERVISION once a coalition formed)."""
        entry = self._instances[name].adopt(ctx, None)
        if navigation is not None:
            entry.navigation = navigation
        self.stack.append(entry)
        self._log(ctx, "adopt", name, reason)

    def unwind_to(self, ctx: RobotContext, name: str, reason: str) -> bool:
        """Pop what lies above ``name`` (e.g. FOLLOW_PATH under way when CLOSE_LOOP's supervisor came
        into view); True if ``name`` is on the stack."""
        names = [entry.name for entry in self.stack]
        if name not in names:
            return False
        while self.stack[-1].name != name:
            self._log(ctx, "interrupt", self.stack.pop().name, reason)
        return True

    def has(self, name: str) -> bool:
        return name in self._instances

    def needs_evaluation(self) -> bool:
        """True when the robot is AVAILABLE and should look for something profitable."""
        return len(self.stack) == 1

    def profit_requests(self, ctx: RobotContext) -> list[ProfitRequest]:
        """One request per enabled profit-centric behaviour (evaluateBehaviours)."""
        return [self._instances[name].profit_request(ctx) for name in self.enabled
                if self._instances[name].profit_centric]

    def evaluate_locally(self, request: ProfitRequest) -> ProfitReply:
        return self._instances[request.behaviour].calculate_profit(request)

    def choose(self, ctx: RobotContext, replies: list[ProfitReply]) -> ProfitReply | None:
        """Adopt the reply with the best positive utility (ties: the first enabled behaviour)."""
        best = None
        for reply in replies:
            if reply.utility > 0.0 and (best is None or reply.utility > best.utility):
                best = reply
        if best is not None:
            self.stack.append(self._instances[best.behaviour].adopt(ctx, best))
            self._log(ctx, "adopt", best.behaviour, f"utility {best.utility:.3f}")
        return best

    def act(self, ctx: RobotContext) -> Move | None:
        """The top behaviour's move for this iteration (implementBehaviour)."""
        entry = self.top
        return self._instances[entry.name].next_move(ctx, entry)
