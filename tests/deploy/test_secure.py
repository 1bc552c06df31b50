"""``agora secure init``: the files it writes, and the mesh they make, enforced by a real Zenoh router.

The router is a router-mode session in the test process opened from the generated
``router.json5`` (TLS on a free loopback port, user/password, default-deny ACL);
every actor is a client session opened from its own generated file. What the
tests assert is what a user would see: who can connect, who hears what, who gets
an answer. A query the ACL drops gets no reply (``NoResponder``); a put it drops
never reaches a subscriber, which the tests show by a later put from the same
session that does arrive (one link keeps its order). The keys come from the ACL
module's own derivation from keys.py, so the tests follow the key space.
"""

from __future__ import annotations

import asyncio
import json
import stat
import uuid
from collections.abc import AsyncIterator, Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
import zenoh

from agora.agents.runtime.ports import free_loopback_port
from agora.agents.runtime import keys
from agora.agents.runtime.bus import Bus, NoResponder
from agora.agents.runtime.zenoh_config import build_config
from agora.deploy.cli import main as agora_main
from agora.deploy.secure import acl
from agora.deploy.secure.init import secure_init
from agora.schemas.common import Ack

ASK_S = 2.0
WAIT_S = 5.0
"""Deadline for a sample or a token to arrive."""


def _chunks(key: str) -> list[str]:
    return key.split("/")


# --------------------------------------------------------------------------- the files


def test_init_writes_every_actors_config_and_keeps_secrets_private(tmp_path: Path) -> None:
    out = tmp_path / "mesh"
    code = agora_main(["secure", "init", str(out), "--robots", "3", "--workers", "2", "--mission", "site"])
    assert code == 0

    names = ["world", "map-aggregator", "coalition-arbiter", "w1", "w2", "recorder", "conductor", "r1", "r2", "r3"]
    assert sorted(p.name for p in out.iterdir()) == sorted(
        ["ca.pem", "ca-key.pem", "router-cert.pem", "router-key.pem", "credentials.txt", "router.json5",
         *(f"{n}.json5" for n in names)])
    for secret in ["ca-key.pem", "router-key.pem", "credentials.txt", *(f"{n}.json5" for n in names)]:
        assert stat.S_IMODE((out / secret).stat().st_mode) == 0o600, secret
    assert stat.S_IMODE(out.stat().st_mode) == 0o700

    users = dict(line.split(":", 1) for line in (out / "credentials.txt").read_text().splitlines())
    assert sorted(users) == sorted(names)
    assert len(set(users.values())) == len(names) and min(len(p) for p in users.values()) >= 24
    for name in names:
        text = (out / f"{name}.json5").read_text()
        config = json.loads(text[text.index("{"):])
        assert config["transport"]["auth"]["usrpwd"] == {"user": name, "password": users[name]}
        assert config["scouting"]["multicast"]["enabled"] is False
        assert config["connect"]["endpoints"] == ["tls/localhost:7447"]
        zenoh.Config.from_file(str(out / f"{name}.json5"))  # Zenoh itself accepts every file
    router = zenoh.Config.from_file(str(out / "router.json5"))
    assert json.loads(router.get_json("access_control/default_permission")) == "deny"


def test_init_refuses_an_existing_folder_unless_forced_and_then_makes_new_secrets(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "mesh"
    secure_init(out, robots=1)
    first = (out / "credentials.txt").read_text()
    (out / "r1.json5").chmod(0o644)

    assert agora_main(["secure", "init", str(out), "--robots", "1"]) == 2
    assert "--force" in capsys.readouterr().err
    assert (out / "credentials.txt").read_text() == first

    assert agora_main(["secure", "init", str(out), "--robots", "1", "--force"]) == 0
    assert (out / "credentials.txt").read_text() != first
    assert stat.S_IMODE((out / "r1.json5").stat().st_mode) == 0o600


def test_init_refuses_a_mission_name_that_is_not_one_key_chunk(tmp_path: Path,
                                                                capsys: pytest.CaptureFixture[str]) -> None:
    assert agora_main(["secure", "init", str(tmp_path / "m"), "--robots", "1", "--mission", "a/b"]) == 2
    assert "mission name" in capsys.readouterr().err
    assert not (tmp_path / "m").exists()


# --------------------------------------------------------------------------- the mesh


@dataclass
class SecureMesh:
    folder: Path
    mission: str
    port: int

    def config(self, name: str) -> zenoh.Config:
        return build_config(config=self.folder / f"{name}.json5")


@pytest.fixture
def secure_mesh(tmp_path: Path) -> Iterator[SecureMesh]:
    """A generated mesh on a free loopback port and its router, open in this process."""
    mesh = SecureMesh(tmp_path / "mesh", f"sec-{uuid.uuid4().hex[:8]}", free_loopback_port())
    secure_init(mesh.folder, robots=2, workers=1, mission=mesh.mission, hosts=["127.0.0.1"], port=mesh.port,
                bind="127.0.0.1")
    router = zenoh.open(build_config(config=mesh.folder / "router.json5"))
    try:
        yield mesh
    finally:
        router.close()


@pytest.fixture
async def as_actor(secure_mesh: SecureMesh) -> AsyncIterator[Callable[[str], Bus]]:
    """``as_actor(name)``: a Bus on the mesh with that actor's generated config; all closed at the end."""
    buses: list[Bus] = []

    def factory(name: str) -> Bus:
        bus = Bus.open(secure_mesh.config(name), mission=secure_mesh.mission, name=f"test/{name}")
        buses.append(bus)
        return bus

    try:
        yield factory
    finally:
        for bus in buses:
            bus.close()


def _without_credentials(mesh: SecureMesh) -> zenoh.Config:
    conf = mesh.config("r1")
    conf.insert_json5("transport/auth/usrpwd", "{}")
    return conf


def test_a_session_without_credentials_or_with_a_wrong_password_or_without_tls_cannot_connect(
        secure_mesh: SecureMesh) -> None:
    zenoh.open(secure_mesh.config("r1")).close()  # the same file with its credentials connects

    with pytest.raises(zenoh.ZError):
        zenoh.open(_without_credentials(secure_mesh))
    wrong = secure_mesh.config("r1")
    wrong.insert_json5("transport/auth/usrpwd/password", json.dumps("not-the-password"))
    with pytest.raises(zenoh.ZError):
        zenoh.open(wrong)
    someone_elses = secure_mesh.config("r1")
    someone_elses.insert_json5("transport/auth/usrpwd/user", json.dumps("r2"))  # r1's password, r2's name
    with pytest.raises(zenoh.ZError):
        zenoh.open(someone_elses)
    plain = secure_mesh.config("r1")
    plain.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{secure_mesh.port}"]))
    with pytest.raises(zenoh.ZError):
        zenoh.open(plain)


async def _serve(bus: Bus, suffixes: list[str]) -> None:
    async def answer(key: str, _request: object) -> Ack:
        return Ack(detail=key)

    for suffix in suffixes:
        bus.queryable(suffix, answer)


async def test_a_robot_asks_on_its_own_keys_and_the_shared_reads_but_not_on_another_robots(
        as_actor: Callable[[str], Bus], wait_routed: Callable[..., object]) -> None:
    for kind, actor_id in [("map-aggregator", "map-aggregator"), ("coalition-arbiter", "coalition-arbiter"),
                           ("world", "world"), ("worker", "w1")]:
        await _serve(as_actor(actor_id), acl.service_queryables(kind, actor_id))
    r1, r2 = as_actor("r1"), as_actor("r2")

    others = [k for k in acl.robot_requests("r2") if "r2" in _chunks(k)]
    assert keys.map_sync("r2") in others and keys.coalition_request("r2", "bid") in others
    for key in others:
        key = key.replace("*", "w1")  # compute/*/profit/r2: worker w1
        await wait_routed(r1, key, "queryable")  # the service's queryable is known to r1's session...
        with pytest.raises(NoResponder):  # ...but r1's query never reaches it
            await r1.ask(key, Ack(), expected=Ack, timeout_s=ASK_S)
        assert (await r2.ask(key, Ack(), expected=Ack, timeout_s=ASK_S)).detail == key  # r2 may

    for key in [*acl.robot_requests("r1"), *acl.SHARED_READS]:
        key = key.replace("*", "w1")  # compute/*/profit/r1: worker w1
        await wait_routed(r1, key, "queryable")
        assert (await r1.ask(key, Ack(), expected=Ack, timeout_s=ASK_S)).detail == key
    await wait_routed(r1, keys.WORLD_TRUTH, "queryable")
    with pytest.raises(NoResponder):  # ground truth is for the recorder and the conductor, not robots
        await r1.ask(keys.WORLD_TRUTH, Ack(), expected=Ack, timeout_s=ASK_S)
    assert (await as_actor("recorder").ask(keys.WORLD_TRUTH, Ack(), expected=Ack, timeout_s=ASK_S)).detail


async def test_a_robot_cannot_serve_a_services_key(as_actor: Callable[[str], Bus],
                                                   wait_routed: Callable[..., object]) -> None:
    r1, recorder = as_actor("r1"), as_actor("recorder")
    await _serve(r1, [keys.MAP_SUMMARY, keys.TEAM])
    # This query leaves r1 after its declarations, on the same link: once it has been answered
    # (here: by nobody), the router has handled the declarations before it.
    with pytest.raises(NoResponder):
        await r1.ask(keys.COALITION_SUMMARY, Ack(), expected=Ack, timeout_s=ASK_S)
    for key in [keys.MAP_SUMMARY, keys.TEAM]:
        with pytest.raises(NoResponder):
            await recorder.ask(key, Ack(), expected=Ack, timeout_s=ASK_S)

    await _serve(as_actor("map-aggregator"), [keys.MAP_SUMMARY])  # the aggregator may
    await wait_routed(recorder, keys.MAP_SUMMARY, "queryable")
    assert (await recorder.ask(keys.MAP_SUMMARY, Ack(), expected=Ack, timeout_s=ASK_S)).detail == keys.MAP_SUMMARY
    replies = await recorder.ask_all(keys.MAP_SUMMARY, Ack(), timeout_s=ASK_S)
    assert len(replies) == 1, replies


class Heard:
    """Raw samples on some key expressions of one Bus, in arrival order, with a change event.

    The subscribers close with the bus.
    """

    def __init__(self, bus: Bus, *suffixes: str) -> None:
        self.samples: list[tuple[str, bytes]] = []
        self._changed = asyncio.Event()
        loop = asyncio.get_running_loop()

        def on_sample(sample: zenoh.Sample) -> None:
            loop.call_soon_threadsafe(self._add, bus.suffix(str(sample.key_expr)), sample.payload.to_bytes())

        for suffix in suffixes:
            # In place on Zenoh's thread (indirect=False): a thread per sample would lose the order.
            bus._declared.append(bus.session.declare_subscriber(
                bus.key(suffix), zenoh.handlers.Callback(on_sample, None, indirect=False)))

    def _add(self, key: str, payload: bytes) -> None:
        self.samples.append((key, payload))
        self._changed.set()

    async def until(self, item: tuple[str, bytes], *, timeout_s: float = WAIT_S) -> list[tuple[str, bytes]]:
        """Every sample so far, once ``item`` is among them."""
        async with asyncio.timeout(timeout_s):
            while item not in self.samples:
                self._changed.clear()
                await self._changed.wait()
        return self.samples


async def test_a_robot_publishes_and_holds_a_token_only_on_its_own_keys(
        as_actor: Callable[[str], Bus], wait_routed: Callable[..., object]) -> None:
    recorder, r1 = as_actor("recorder"), as_actor("r1")
    heard = Heard(recorder, keys.ALL_LOOP_CLOSES)
    await wait_routed(r1, keys.robot_loop_close("r1"), "subscriber")

    forged = (keys.robot_loop_close("r2"), b"forged by r1")
    mine = (keys.robot_loop_close("r1"), b"r1's own")
    r1.session.put(r1.key(forged[0]), forged[1])
    r1.session.put(r1.key(mine[0]), mine[1])
    assert await heard.until(mine) == [mine]  # r1's own arrived, the forged one (sent first) never did

    r1.declare_token(keys.alive("robot", "r2"))
    r1.declare_token(keys.alive("map-aggregator", "map-aggregator"))
    r1.declare_token(keys.alive("robot", "r1"))
    seen: set[str] = set()
    changed = asyncio.Event()

    def on_token(key: str, alive: bool) -> None:
        seen.add(key)
        changed.set()

    recorder.watch_liveliness(keys.alive_all(), on_token)
    while keys.alive("robot", "r1") not in seen:
        changed.clear()
        await asyncio.wait_for(changed.wait(), WAIT_S)
    assert seen == {keys.alive("robot", "r1")}


async def test_only_the_conductor_drives_the_clock_and_hears_the_robots_done(
        as_actor: Callable[[str], Bus], wait_routed: Callable[..., object]) -> None:
    conductor, world, r1 = as_actor("conductor"), as_actor("world"), as_actor("r1")
    ticks = Heard(world, keys.CLOCK_TICK)
    done = Heard(conductor, keys.CLOCK_DONE_ALL)
    await wait_routed(r1, keys.CLOCK_TICK, "subscriber")
    await wait_routed(r1, keys.clock_done("r1"), "subscriber")

    r1.session.put(r1.key(keys.CLOCK_TICK), b"forged tick")  # a robot may not clock the mission...
    r1.session.put(r1.key(keys.clock_done("r2")), b"forged done")  # ...nor report for another robot
    r1.session.put(r1.key(keys.clock_done("r1")), b"r1 done")
    assert await done.until((keys.clock_done("r1"), b"r1 done")) == [(keys.clock_done("r1"), b"r1 done")]
    # Sent once the router has handled r1's puts: had it let r1's tick through, that tick came first.
    conductor.session.put(conductor.key(keys.CLOCK_TICK), b"tick 1")
    assert await ticks.until((keys.CLOCK_TICK, b"tick 1")) == [(keys.CLOCK_TICK, b"tick 1")]

    await _serve(world, [keys.clock_commit("world")])
    await wait_routed(conductor, keys.clock_commit("world"), "queryable")
    await wait_routed(r1, keys.clock_commit("world"), "queryable")
    assert (await conductor.ask(keys.clock_commit("world"), Ack(), expected=Ack, timeout_s=ASK_S)).detail
    with pytest.raises(NoResponder):
        await r1.ask(keys.clock_commit("world"), Ack(), expected=Ack, timeout_s=ASK_S)


async def test_the_recorder_hears_every_robot_and_the_worlds_truth(
        as_actor: Callable[[str], Bus], wait_routed: Callable[..., object]) -> None:
    recorder, world, r2 = as_actor("recorder"), as_actor("world"), as_actor("r2")
    heard = Heard(recorder, keys.ALL_ROBOT_STATES)
    truths = Heard(recorder, keys.ALL_ROBOT_TRUTHS)
    await wait_routed(r2, keys.robot_state("r2"), "subscriber")
    await wait_routed(world, keys.robot_truth("r2"), "subscriber")

    r2.session.put(r2.key(keys.robot_truth("r2")), b"r2's own idea of the truth")  # truth is the world's
    r2.session.put(r2.key(keys.robot_state("r2")), b"r2 state")
    assert await heard.until((keys.robot_state("r2"), b"r2 state")) == [(keys.robot_state("r2"), b"r2 state")]
    world.session.put(world.key(keys.robot_truth("r2")), b"truth of r2")  # after r2's puts were handled
    assert await truths.until((keys.robot_truth("r2"), b"truth of r2")) == [(keys.robot_truth("r2"), b"truth of r2")]


async def test_each_actor_serves_its_own_statistics_to_the_operator_and_no_one_elses(
        as_actor: Callable[[str], Bus], wait_routed: Callable[..., object]) -> None:
    r1, r2, recorder = as_actor("r1"), as_actor("r2"), as_actor("recorder")
    [mine] = acl.own_stats("robot", "r1")
    [aggregators] = acl.own_stats("map-aggregator", "map-aggregator")
    await _serve(r2, [mine, aggregators])  # r2 pretends to be r1 and the aggregator: never asked
    with pytest.raises(NoResponder):  # sent after r2's declarations on its link
        await r2.ask(keys.TEAM, Ack(), expected=Ack, timeout_s=ASK_S)
    for key in [mine, aggregators]:
        with pytest.raises(NoResponder):
            await recorder.ask(key, Ack(), expected=Ack, timeout_s=ASK_S)

    await _serve(r1, [mine])
    await wait_routed(recorder, mine, "queryable")
    assert (await recorder.ask(mine, Ack(), expected=Ack, timeout_s=ASK_S)).detail == mine
    assert (await as_actor("conductor").ask(mine, Ack(), expected=Ack, timeout_s=ASK_S)).detail == mine
    await _serve(as_actor("map-aggregator"), [aggregators])
    await wait_routed(r1, aggregators, "queryable")
    assert (await recorder.ask(aggregators, Ack(), expected=Ack, timeout_s=ASK_S)).detail == aggregators
    with pytest.raises(NoResponder):  # robots do not survey the others
        await r1.ask(aggregators, Ack(), expected=Ack, timeout_s=ASK_S)
