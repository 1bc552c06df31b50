"""Messages shared by every actor: poses, errors, the lockstep clock."""

from __future__ import annotations

from dataclasses import dataclass

from agora.schemas.codec import message, spec


@message
@dataclass(frozen=True)
class PoseData:
    """A planar pose in the world frame."""

    x_m: float = spec("x position [m]")
    y_m: float = spec("y position [m]")
    theta_rad: float = spec("heading, counter-clockwise from +x [rad]", lo=-7.0, hi=7.0)


@message
@dataclass(frozen=True)
class ErrorReply:
    """A typed refusal: the request changed nothing."""

    code: str = spec("machine-readable reason, e.g. 'malformed', 'out_of_bounds', 'too_inaccurate'")
    message: str = spec("what was wrong, for a person")
    field: str = spec("the offending field, or '' if none", default="")


@message
@dataclass(frozen=True)
class Ack:
    """A request was taken; nothing else to say."""

    detail: str = spec("optional note", default="")


@message
@dataclass(frozen=True)
class ClockTick:
    """The conductor starts lockstep tick ``tick``."""

    tick: int = spec("tick number", lo=0)
    final: bool = spec("the mission ends: hand in what is unsold, do not move", default=False)


@message
@dataclass(frozen=True)
class ClockDone:
    """An actor finished its work for ``tick``."""

    actor: str = spec("actor id")
    tick: int = spec("tick number", lo=0)


@message
@dataclass(frozen=True)
class CommitRequest:
    """Commit everything staged during ``tick`` in canonical order."""

    tick: int = spec("tick number", lo=0)


@message
@dataclass(frozen=True)
class Metrics:
    """Mission figures published by the conductor, for the recorder and the CLI."""

    values: dict[str, float] = spec("metric name to value")
