"""One way for the robot to ask a service: the ask, the failure as a value, one log line, one count.

Every request a robot makes of the aggregator, the arbiter or the team service has a
deadline and a typed answer (docs/architecture.md, "Reliability"). A robot that cannot
reach them keeps exploring alone (the thesis's robots are autonomous, 2.2): a failed ask
is a value the caller acts on (:class:`Unanswered`), never an exception it must catch.
The client classifies the failure (nobody serves the key, no answer in time, the service
is busy, it refused the request, or refused it as forged), counts it by service and kind
for the robot's ``stats``, and logs it once: the first failure of a service (or a change
of kind) at INFO and its repeats at DEBUG, a refusal at WARNING (it is about the robot's
own data), and the service answering again at INFO.
"""

from __future__ import annotations

import enum
import logging
from collections import Counter
from dataclasses import dataclass
from typing import Any, Protocol, TypeVar

from agora.agents.runtime.transport import AskTimeout, BusError, NoResponder, RemoteError

log = logging.getLogger(__name__)
T = TypeVar("T")


class Asker(Protocol):
    """What the robot's parts need of a bus: the Zenoh bus or an in-process one."""

    name: str

    async def ask(self, suffix: str, msg: Any | None = None, *, expected: type[T], timeout_s: float = 2.0) -> T: ...


class Failure(enum.Enum):
    """Why a service did not answer a request."""

    NO_RESPONDER = "no_responder"
    """Nobody serves the key (the service is not running, or the link is down)."""
    TIMEOUT = "timeout"
    """No answer before the deadline."""
    BUSY = "busy"
    """The service is over this robot's budget: ask again later."""
    REFUSED = "refused"
    """The service refused the request with a typed error: asking again changes nothing."""
    FORGED = "forged"
    """The service refused the request as naming another robot than its key (a misconfigured robot)."""


@dataclass(frozen=True)
class Unanswered:
    """A request that got no reply: which service, why, and the service's own words."""

    service: str
    failure: Failure
    detail: str
    code: str = ""
    """The responder's error code (``ErrorReply.code``) for BUSY, REFUSED and FORGED."""

    @property
    def final(self) -> bool:
        """The service answered, and no: the same request would be refused again."""
        return self.failure in (Failure.REFUSED, Failure.FORGED)


def classify(service: str, exc: BusError) -> Unanswered:
    """The failure a bus error stands for."""
    if isinstance(exc, RemoteError):
        code = exc.error.code
        failure = Failure.BUSY if code == "busy" else Failure.FORGED if code == "forged" else Failure.REFUSED
        return Unanswered(service, failure, str(exc), code)
    if isinstance(exc, AskTimeout):
        return Unanswered(service, Failure.TIMEOUT, str(exc))
    if isinstance(exc, NoResponder):
        return Unanswered(service, Failure.NO_RESPONDER, str(exc))
    return Unanswered(service, Failure.NO_RESPONDER, str(exc))  # a bus error of its own kind: nobody answered


class ServiceClient:
    """Asks services for one robot; counts and logs their failures (see the module docstring)."""

    def __init__(self, bus: Asker, *, rid: str, timeout_s: float) -> None:
        self.bus = bus
        self.rid = rid
        self.timeout_s = timeout_s
        """The deadline of every ask unless the call names its own [s]."""
        self.failures: Counter[tuple[str, Failure]] = Counter()
        """Failed asks by (service, failure)."""
        self.answered: Counter[str] = Counter()
        """Answered asks by service."""
        self._failing: dict[str, Failure] = {}
        """Services whose last ask failed, and how."""

    async def ask(self, service: str, key: str, msg: Any, *, expected: type[T], then: str = "",
                  if_refused: str = "", timeout_s: float | None = None) -> T | Unanswered:
        """The reply of the service on ``key``, or why there is none.

        service: a short name for the log and the counts ("map_sync", "team", ...);
        then: what the robot does without the reply, for the log line ("exploring alone");
        if_refused: the same when the service refused the request (default: ``then``).
        """
        try:
            reply = await self.bus.ask(key, msg, expected=expected,
                                       timeout_s=self.timeout_s if timeout_s is None else timeout_s)
        except BusError as exc:
            unanswered = classify(service, exc)
            self._failed(unanswered, (if_refused or then) if unanswered.final else then)
            return unanswered
        self.answered[service] += 1
        if self._failing.pop(service, None) is not None:
            log.info("%s: %s answers again", self.rid, service)
        return reply

    def _failed(self, unanswered: Unanswered, then: str) -> None:
        service, failure = unanswered.service, unanswered.failure
        self.failures[(service, failure)] += 1
        level = logging.WARNING if unanswered.final else (
            logging.DEBUG if self._failing.get(service) is failure else logging.INFO)
        self._failing[service] = failure
        log.log(level, "%s: %s: %s (%s)%s", self.rid, service, failure.value, unanswered.detail,
                f"; {then}" if then else "")

    def figures(self) -> dict[str, float]:
        """Failed asks by service and kind, for the robot's stats (``unanswered/map sync/timeout``)."""
        return {f"unanswered/{service}/{failure.value}": float(n)
                for (service, failure), n in sorted(self.failures.items(), key=lambda item: (item[0][0],
                                                                                              item[0][1].value))}
