"""When a robot stops for good (4.3, 5.3): its battery is empty, its data would be refused, or nothing pays.

The same check ends every iteration, in lockstep and running free (issue 27.5: a
free-running robot stops at emax as a lockstep one does), and it holds even when the
iteration failed part-way. It is a pure function of what the robot knows, so that it is
tested without a robot.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class StopCheck:
    """What the stop check looks at, at the end of one iteration."""

    battery_j: float
    """Energy left [J]."""
    error_cells2: float
    """The localisation error magnitude (3.2.2) [cells²]."""
    emax: float
    """Data with a larger error is refused and earns nothing (3.2.2) [cells²]."""
    idle_ticks: int
    """Iterations in a row with nothing profitable to do."""
    idle_limit: int
    """Stop after this many idle iterations (0: never)."""
    may_go_on_above_emax: bool = False
    """An explorer whose loop close will bring the error back (COLLABORATION, 5.2.3)."""
    waiting_as_landmark: bool = False
    """An idle robot accurate enough to supervise, while partners may still need it (5.2.2)."""


def stop_reason(check: StopCheck) -> str:
    """Why the robot stops now, or "" to go on."""
    if check.battery_j <= 0.0:
        return "battery empty"
    if check.error_cells2 > check.emax and not check.may_go_on_above_emax:
        return "localisation error above emax: its data would be refused"
    if check.idle_limit and check.idle_ticks >= check.idle_limit and not check.waiting_as_landmark:
        return f"nothing profitable for {check.idle_ticks} iterations"
    return ""
