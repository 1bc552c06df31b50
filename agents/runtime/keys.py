"""The key space, in one place (docs/architecture.md, the key space).

Every key lives under ``agora/{mission}/``; these functions return the suffix
after that prefix. Everything a robot originates travels on a key that carries
its id (:func:`sender` reads it back), so that a receiver can refuse a payload
that claims another robot's id and access control can let each robot write
only its own keys.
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

MAP_AREA = "map/area"
MAP_TARGETS = "map/targets"
MAP_WIDE_AREA = "map/wide"
MAP_SUMMARY = "map/summary"
TEAM = "team"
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


def map_submit(rid: str) -> str:
    """Where robot ``rid`` offers a local map for sale (``"*"``: what the aggregator serves)."""
    return f"map/submit/{rid}"


def map_sync(rid: str) -> str:
    return f"map/sync/{rid}"


def map_blocked(rid: str) -> str:
    """Where robot ``rid`` reports a wide-area target it found unreachable (4.2.5)."""
    return f"map/blocked/{rid}"


def team_report(rid: str) -> str:
    """Where robot ``rid`` reports its state to the aggregator's team table."""
    return f"team/report/{rid}"


def compute_profit(wid: str, rid: str) -> str:
    """Where robot ``rid`` asks worker ``wid`` to evaluate a behaviour (``"*"`` for either: what a worker
    serves, or what a robot may ask of any worker). The request names its robot, so the key does too."""
    return f"compute/{wid}/profit/{rid}"


def stats(kind: str, actor_id: str) -> str:
    """Where an actor answers what it says about itself (ActorStats)."""
    return f"stats/{kind}/{actor_id}"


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


WORLD_REQUESTS = ("spawn", "move", "capture")
"""What a robot's sim driver asks the world."""


def world_request(rid: str, kind: str) -> str:
    """Where robot ``rid``'s driver asks the world (``"*"``: what the world serves)."""
    if kind not in WORLD_REQUESTS:
        raise ValueError(f"world request {kind!r} is not one of {WORLD_REQUESTS}")
    return f"world/{rid}/{kind}"


WORLD_TRUTH = "world/truth"

_SENDER_IN_SECOND = ("robots", "coalitions", "world")
"""Key roots whose second chunk is the robot id: ``robots/{rid}/...``, ``coalitions/{rid}/...``,
``world/{rid}/...``."""
_SENDER_LAST = ("map/submit", "map/sync", "map/blocked", "team/report", "clock/done")
"""Keys ``{root}/{rid}`` whose last chunk is the robot id."""


def sender(key: str) -> str:
    """The robot id a robot-originated key carries ('' for a key that carries none).

    ``key`` is a suffix after the mission prefix, as bus handlers receive it.
    """
    chunks = key.split("/")
    if len(chunks) == 4 and chunks[0] == "compute" and chunks[2] == "profit":  # compute/{wid}/profit/{rid}
        return chunks[3]
    if len(chunks) >= 3 and chunks[0] in _SENDER_IN_SECOND:
        return chunks[1]
    if len(chunks) == 3 and f"{chunks[0]}/{chunks[1]}" in _SENDER_LAST:
        return chunks[2]
    return ""


def last_chunk(key: str) -> str:
    """The final chunk of a key (an actor id in ``alive/kind/id``)."""
    return key.rsplit("/", 1)[-1]
