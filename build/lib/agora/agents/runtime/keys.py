"""The key space, in one place (DESIGN.md, 'Key space').

Every key lives under ``agora/{mission}/``; these functions return the suffix
after that prefix. Keys that belong to one robot carry its id so that access
control can let each robot write only its own keys.
"""

from __future__ import annotations

ROOT = "agora"


def prefix(mission: str) -> str:
    """The mission's key prefix."""
    if not mission or "/" in mission or "*" in mission:
        raise ValueError(f"mission name {mission!r} must be a non-empty single key chunk")
    return f"{ROOT}/{mission}"


def robot_state(rid: str) -> str:
    return f"robots/{rid}/state"


def robot_truth(rid: str) -> str:
    return f"robots/{rid}/truth"


def robot_sensor(rid: str, sensor: str) -> str:
    return f"robots/{rid}/sensors/{sensor}"


def robot_loop_close(rid: str) -> str:
    return f"robots/{rid}/loop_close"


ALL_ROBOT_STATES = "robots/*/state"
ALL_LOOP_CLOSES = "robots/*/loop_close"
ALL_ROBOT_TRUTHS = "robots/*/truth"
ALL_FOOTPRINTS = "robots/*/sensors/footprint"

MAP_SUBMIT = "map/submit"
MAP_AREA = "map/area"
MAP_TARGETS = "map/targets"
MAP_WIDE_AREA = "map/wide"
MAP_BLOCKED = "map/blocked"
MAP_SUMMARY = "map/summary"
TEAM = "team"
TEAM_REPORT = "team/report"
TEAM_EVENTS = "team/events"
"""The team state, published whenever a robot goes or comes back (liveliness)."""
METRICS = "metrics"


COALITION_REQUESTS = ("propose", "bid", "leave", "view")
"""What a robot asks the Coalition Arbiter."""


def coalition_request(rid: str, kind: str) -> str:
    """Where robot ``rid`` sends a coalition request: its own key, so access control can keep
    one robot from proposing, bidding or leaving in another's name."""
    if kind not in COALITION_REQUESTS:
        raise ValueError(f"coalition request {kind!r} is not one of {COALITION_REQUESTS}")
    return f"coalitions/{rid}/{kind}"


def coalition_requests(kind: str) -> str:
    """Every robot's key for one kind of coalition request (what the arbiter serves)."""
    return coalition_request("*", kind)


COALITION_SUMMARY = "coalitions/summary"
COALITION_EVENTS = "coalitions/events"


def map_sync(rid: str) -> str:
    return f"map/sync/{rid}"


def compute_profit(wid: str) -> str:
    return f"compute/{wid}/profit"


def alive(kind: str, actor_id: str) -> str:
    return f"alive/{kind}/{actor_id}"


def alive_all(kind: str = "*") -> str:
    return f"alive/{kind}/*"


CLOCK_TICK = "clock/tick"


def clock_done(actor: str) -> str:
    return f"clock/done/{actor}"


CLOCK_DONE_ALL = "clock/done/*"


def clock_commit(actor: str) -> str:
    return f"clock/commit/{actor}"


WORLD_SPAWN = "world/spawn"
WORLD_MOVE = "world/move"
WORLD_CAPTURE = "world/capture"
WORLD_TRUTH = "world/truth"


def last_chunk(key: str) -> str:
    """The final chunk of a key (an actor id in ``alive/kind/id``)."""
    return key.rsplit("/", 1)[-1]
