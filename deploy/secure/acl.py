"""Who may do what on the mesh: the router's ``access_control`` block, from the key space.

Every key comes from agents/runtime/keys.py, so the rules follow it. The router
denies by default; each actor is a Zenoh user (its name: ``r1``, ``world``,
``map-aggregator``, ...) and gets exactly:

- a robot: publish on its own keys (``robots/{rid}/...``, ``clock/done/{rid}``),
  hold its own liveliness token, ask on its own request keys (its id in the key:
  ``map/sync/{rid}``, ``coalitions/{rid}/...``, ``compute/*/profit/{rid}``) and ask the
  shared reads (``map/summary``, ``team``, ...). It serves nothing but
  its own statistics;
- a service: serve (declare a queryable and reply on) its own keys and publish
  its events; nobody else may serve them;
- the recorder and the conductor: listen to what they record or clock, and ask
  what they need.

Every actor also serves its own statistics (``stats/{kind}/{id}``, issue 27, where
keys.py has that key), which the recorder's and the conductor's credentials may
ask. Messages travelling from the router to a client (egress) are allowed on the
mission's keys, except queries towards a robot other than about its statistics. Identity
in the payload is checked by the receivers (issue 26, point 1); this ACL makes
the key itself trustworthy: only ``r1``'s credentials can write on ``r1``'s keys.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from agora.agents.runtime import keys

SERVICE_KINDS = ("world", "map-aggregator", "coalition-arbiter", "worker")
OBSERVER_KINDS = ("recorder", "conductor")

EVERY_MESSAGE = ("put", "delete", "declare_subscriber", "query", "reply", "declare_queryable",
                 "liveliness_token", "declare_liveliness_subscriber", "liveliness_query")
"""Zenoh 1.x ACL message kinds (zenoh-config ``AclMessage``)."""


# --------------------------------------------------------------------------- the key space, per role

def robot_publications(rid: str) -> list[str]:
    """Where robot ``rid`` publishes: only keys carrying its id."""
    return [keys.robot_state(rid), keys.robot_sensor(rid, "*"), keys.robot_loop_close(rid), keys.clock_done(rid)]


def robot_requests(rid: str) -> list[str]:
    """Where robot ``rid`` asks in its own name: only keys carrying its id."""
    return [keys.map_submit(rid), keys.map_sync(rid), keys.map_blocked(rid), keys.team_report(rid),
            *(keys.coalition_request(rid, kind) for kind in keys.COALITION_REQUESTS),
            *(keys.world_request(rid, kind) for kind in keys.WORLD_REQUESTS), keys.compute_profit("*", rid)]


SHARED_READS = (keys.MAP_AREA, keys.MAP_TARGETS, keys.MAP_WIDE_AREA, keys.MAP_SUMMARY, keys.TEAM,
                keys.COALITION_SUMMARY)
"""What any robot may ask without naming itself."""

SHARED_PUBLICATIONS = (keys.TEAM_EVENTS, keys.COALITION_EVENTS, keys.METRICS, keys.CLOCK_TICK)
"""What the services and the conductor publish for everyone."""


def service_queryables(kind: str, actor_id: str) -> list[str]:
    """The keys service ``kind``/``actor_id`` serves (declares a queryable on and replies on)."""
    every_robot = "*"
    if kind == "world":
        return [*(keys.world_request(every_robot, k) for k in keys.WORLD_REQUESTS), keys.WORLD_TRUTH,
                keys.clock_commit(actor_id)]
    if kind == "map-aggregator":
        return [keys.map_submit(every_robot), keys.map_sync(every_robot), keys.map_blocked(every_robot),
                keys.team_report(every_robot), keys.MAP_AREA, keys.MAP_TARGETS, keys.MAP_WIDE_AREA, keys.MAP_SUMMARY,
                keys.TEAM, keys.clock_commit(actor_id)]
    if kind == "coalition-arbiter":
        return [*(keys.coalition_requests(k) for k in keys.COALITION_REQUESTS), keys.COALITION_SUMMARY,
                keys.clock_commit(actor_id)]
    if kind == "worker":
        return [keys.compute_profit(actor_id, "*")]
    raise ValueError(f"{kind!r} is not a service kind {SERVICE_KINDS}")


def service_publications(kind: str) -> list[str]:
    """What service ``kind`` publishes."""
    return {"world": [keys.robot_truth("*")], "map-aggregator": [keys.TEAM_EVENTS],
            "coalition-arbiter": [keys.COALITION_EVENTS], "worker": []}[kind]


def own_stats(actor_kind: str, actor_id: str) -> list[str]:
    """The statistics key an actor serves about itself (``agora status`` asks it)."""
    return [keys.stats(actor_kind, actor_id)]


RECORDER_SUBSCRIPTIONS = (keys.ALL_ROBOT_STATES, keys.ALL_ROBOT_TRUTHS, keys.robot_sensor("*", "*"),
                          keys.ALL_LOOP_CLOSES, *SHARED_PUBLICATIONS)
RECORDER_REQUESTS = (*SHARED_READS, keys.WORLD_TRUTH, *own_stats("*", "*"))
"""The recorder's credentials are also an operator's (``agora status``: every actor's statistics)."""
CONDUCTOR_PUBLICATIONS = (keys.CLOCK_TICK, keys.METRICS)
CONDUCTOR_REQUESTS = (*SHARED_READS, keys.WORLD_TRUTH, keys.clock_commit("*"), *own_stats("*", "*"))


# --------------------------------------------------------------------------- actors and rules

@dataclass(frozen=True)
class Actor:
    """One actor of the mesh: its user name is its id."""

    kind: str
    actor_id: str

    @property
    def name(self) -> str:
        return self.actor_id


def mesh_actors(*, robots: int, workers: int) -> list[Actor]:
    """Every actor of a mesh: world, map aggregator, coalition arbiter, workers, recorder, conductor, robots."""
    if robots < 1:
        raise ValueError(f"--robots must be at least 1, got {robots}")
    if workers < 0:
        raise ValueError(f"--workers must be 0 or more, got {workers}")
    return [Actor("world", "world"), Actor("map-aggregator", "map-aggregator"),
            Actor("coalition-arbiter", "coalition-arbiter"),
            *(Actor("worker", f"w{i + 1}") for i in range(workers)),
            Actor("recorder", "recorder"), Actor("conductor", "conductor"),
            *(Actor("robot", f"r{i + 1}") for i in range(robots))]


@dataclass
class _Grants:
    """Ingress grants of one actor: message kind -> key suffixes."""

    by_message: dict[str, list[str]] = field(default_factory=dict)

    def allow(self, messages: tuple[str, ...] | str, suffixes: list[str] | tuple[str, ...]) -> None:
        for message in (messages,) if isinstance(messages, str) else messages:
            self.by_message.setdefault(message, []).extend(suffixes)


SERVE = ("declare_queryable", "reply")
LISTEN_LIVELINESS = ("declare_liveliness_subscriber", "liveliness_query")


def ingress_grants(actor: Actor) -> dict[str, list[str]]:
    """What ``actor`` may send into the router: message kind -> key suffixes (under the mission prefix)."""
    g = _Grants()
    g.allow("liveliness_token", [keys.alive(actor.kind, actor.actor_id)])
    g.allow(LISTEN_LIVELINESS, [keys.alive_all()])
    g.allow(SERVE, own_stats(actor.kind, actor.actor_id))
    if actor.kind == "robot":
        g.allow("put", robot_publications(actor.actor_id))
        g.allow("query", [*robot_requests(actor.actor_id), *SHARED_READS])
        g.allow("declare_subscriber", list(SHARED_PUBLICATIONS))
    elif actor.kind in SERVICE_KINDS:
        g.allow(SERVE, service_queryables(actor.kind, actor.actor_id))
        g.allow("put", service_publications(actor.kind))
        g.allow("declare_subscriber", [keys.CLOCK_TICK])
    elif actor.kind == "recorder":
        g.allow("declare_subscriber", list(RECORDER_SUBSCRIPTIONS))
        g.allow("query", list(RECORDER_REQUESTS))
    elif actor.kind == "conductor":
        g.allow("put", list(CONDUCTOR_PUBLICATIONS))
        g.allow("declare_subscriber", [keys.CLOCK_DONE_ALL])
        g.allow("query", list(CONDUCTOR_REQUESTS))
    else:
        raise ValueError(f"no access rules for actor kind {actor.kind!r}")
    return {message: list(dict.fromkeys(suffixes)) for message, suffixes in g.by_message.items() if suffixes}


def egress_messages(actor: Actor) -> tuple[str, ...]:
    """What the router may send to ``actor``: everything on the mission's keys, but queries only to services."""
    if actor.kind in SERVICE_KINDS:
        return EVERY_MESSAGE
    return tuple(m for m in EVERY_MESSAGE if m != "query")


def access_control(actors: list[Actor], *, mission: str) -> dict[str, Any]:
    """The router's ``access_control`` block: default deny, one subject and one policy per actor."""
    prefix = keys.prefix(mission)
    rules: list[dict[str, Any]] = []
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []
    for actor in actors:
        ids = []
        for message, suffixes in sorted(ingress_grants(actor).items()):
            rule_id = f"{actor.name}-{message}"
            rules.append({"id": rule_id, "permission": "allow", "flows": ["ingress"], "messages": [message],
                          "key_exprs": [f"{prefix}/{s}" for s in suffixes]})
            ids.append(rule_id)
        rule_id = f"{actor.name}-receive"
        rules.append({"id": rule_id, "permission": "allow", "flows": ["egress"],
                      "messages": list(egress_messages(actor)), "key_exprs": [f"{prefix}/**"]})
        ids.append(rule_id)
        if "query" not in egress_messages(actor) and own_stats(actor.kind, actor.actor_id):
            rule_id = f"{actor.name}-asked"  # the one query a robot answers: about itself
            rules.append({"id": rule_id, "permission": "allow", "flows": ["egress"], "messages": ["query"],
                          "key_exprs": [f"{prefix}/{k}" for k in own_stats(actor.kind, actor.actor_id)]})
            ids.append(rule_id)
        subjects.append({"id": actor.name, "usernames": [actor.name]})
        policies.append({"id": actor.name, "rules": ids, "subjects": [actor.name]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}
