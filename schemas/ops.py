"""What an actor says about itself when asked (``stats/{kind}/{id}``): for operators."""

from __future__ import annotations

from dataclasses import dataclass

from agora.schemas.codec import message, spec


@message
@dataclass(frozen=True)
class ActorStats:
    """One actor's figures, as ``agora status`` and ``agora top`` show them."""

    kind: str = spec("actor kind: robot, worker, map-aggregator, ...")
    id: str = spec("actor id within its kind")
    host: str = spec("host name of the process")
    pid: int = spec("process id", lo=0)
    version: str = spec("agora version of the process")
    uptime_s: float = spec("seconds since the actor started", lo=0.0)
    messages_in: int = spec("samples and queries received", lo=0)
    messages_out: int = spec("samples published, queries asked and replies sent", lo=0)
    queue_depth: int = spec("items waiting in the actor's mailbox", lo=0)
    dropped: int = spec("items dropped because the mailbox was full", lo=0)
    errors: dict[str, int] = spec("failures by kind (bad payloads, handler errors, ...)", default_factory=dict)
    figures: dict[str, float] = spec("the kind's own figures: a worker's served count, a robot's tick, ...",
                                     default_factory=dict)
    labels: dict[str, str] = spec("the kind's own words: a robot's behaviour, the map hash, ...",
                                  default_factory=dict)
