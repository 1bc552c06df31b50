"""Identity comes from the key, never from the payload (docs/architecture.md, the trust model).

Everything a robot originates travels on a key that carries its id
(:func:`agora.agents.runtime.keys.sender`). A payload that names another robot
than its key is forged: a query gets ``ErrorReply(code="forged")`` naming the
field, a sample is dropped and counted. This is the one place that decides it;
the bus applies it to every queryable and subscription declared with a
``sender`` field (see :class:`agora.agents.runtime.bus.Bus`).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from agora.agents.runtime import keys
from agora.schemas.common import ErrorReply

SenderField = str | Mapping[type, str]
"""The payload field that names the sending robot: one name, or one per message type."""


def sender_field(spec: SenderField, msg: Any) -> str:
    """Which field of ``msg`` names its sender under ``spec``."""
    if isinstance(spec, str):
        return spec
    return spec[type(msg)]


def forged(key: str, msg: Any, spec: SenderField) -> ErrorReply | None:
    """``None`` if ``msg`` names the robot its key carries, else the ``forged`` refusal.

    ``key`` is the key suffix (after the mission prefix) the message came on.
    """
    field = sender_field(spec, msg)
    claimed = getattr(msg, field)
    on_key = keys.sender(key)
    if on_key and claimed == on_key:
        return None
    where = f"the key of {on_key!r}" if on_key else "a key that names no robot"
    return ErrorReply(code="forged", message=f"{type(msg).__name__} for {claimed!r} came on {where} ({key})",
                      field=field)
