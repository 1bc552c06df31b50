"""A whole free-running mission on the mesh ``agora secure init`` makes, in separate processes.

``agora secure init`` (run as a user would) writes the folder for a free loopback
port; ``agora router --config DIR/router.json5`` and ``agora agent KIND --config
DIR/NAME.json5`` start from those files alone (TLS, user/password, default-deny
ACL). The test joins with generated credentials of its own and shows what
issue 26 asks: the map grows; a session without credentials cannot connect; a
session with r1's credentials cannot ask on r2's keys, cannot publish on them and
cannot serve a service's key, while r2's credentials reach the same services.
"""

from __future__ import annotations

import asyncio
import os
import subprocess
import sys
import uuid
from collections.abc import Awaitable, Callable
from pathlib import Path

import pytest
import zenoh

from agora.agents.runtime.ports import free_loopback_port
from agora.agents.runtime import keys
from agora.agents.runtime.bus import Bus, NoResponder, RemoteError
from agora.agents.runtime.zenoh_config import build_config
from agora.deploy.secure import acl
from agora.schemas.common import Ack
from agora.schemas.mapping import MapSummary, TeamState
from tests.deploy.procs import REPO, Mesh
from tests.deploy.test_secure import Heard
from tests.deploy.test_mesh import START_S, LivelinessView, MeshGuard, StateWatch, _mapped_cells, _summary

TEST_S = 90.0
"""The whole test, start to clean stop (TLS and six processes on 2 busy cores)."""
ASK_S = 3.0

SERVICES = [("world", "world", ["--robots", "2"]), ("map-aggregator", "map-aggregator", []),
            ("coalition-arbiter", "coalition-arbiter", []), ("worker", "w1", [])]


def _init(folder: Path, *, mission: str, port: int) -> None:
    """The user's command, as a process of its own."""
    done = subprocess.run([sys.executable, "-m", "agora.deploy.cli", "secure", "init", str(folder), "--robots", "2",
                           "--workers", "1", "--mission", mission, "--host", "127.0.0.1", "--port", str(port),
                           "--bind", "127.0.0.1"], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr


async def _reaches(bus: Bus, key: str) -> bool:
    """Whether a query on ``key`` reaches a responder: any answer, a typed refusal included (an Ack
    payload is malformed for every service key, so the asker changes nothing)."""
    try:
        await bus.ask(key, Ack(detail="probe"), expected=object, timeout_s=ASK_S)
    except RemoteError:
        return True
    except NoResponder:
        return False
    return True


@pytest.mark.slow
@pytest.mark.timeout(TEST_S + 30)
async def test_a_mission_on_the_generated_secure_mesh_maps_the_floor_and_confines_each_robot(
        tmp_path: Path, wait_routed: Callable[..., Awaitable[None]], asyncio_debug: None) -> None:
    folder, port = tmp_path / "mesh", free_loopback_port()
    mission = f"secure-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    _init(folder, mission=mission, port=port)
    guard = MeshGuard("secure", mesh=Mesh(mission, config_dir=folder, port=port))

    def bus(actor: str) -> Bus:
        return Bus.open(build_config(config=folder / f"{actor}.json5"), mission=mission, name=f"test/{actor}")

    with guard.mesh as mesh:
        async with asyncio.timeout(TEST_S):
            router = mesh.start_router()
            assert "running" in await guard.line(router, "agora router ")

            # Without credentials (the robot's own file, its user and password taken out): no session.
            anonymous = build_config(config=folder / "r1.json5")
            anonymous.insert_json5("transport/auth/usrpwd", "{}")
            with pytest.raises(zenoh.ZError):
                await asyncio.to_thread(zenoh.open, anonymous)

            async with bus("recorder") as watcher:
                live = LivelinessView(watcher)
                states = StateWatch(watcher, "r1")
                daemons = {actor_id: mesh.start_agent(kind, *extra, actor_id=actor_id)
                           for kind, actor_id, extra in SERVICES}
                await asyncio.gather(*(guard.line(d, f"agora agent {kind} {actor_id}: running")
                                       for (kind, actor_id, _), d in zip(SERVICES, daemons.values(), strict=True)))
                need = {keys.alive(kind, actor_id) for kind, actor_id, _ in SERVICES}
                await guard.within(live.until(lambda alive: need <= alive), timeout_s=START_S,
                                   what=f"tokens {sorted(need)}")
                robot = mesh.start_agent("robot", "--period", "0.02", actor_id="r1")
                await guard.line(robot, "agora agent robot r1: running")

                # The mission maps the floor: r1 is paid, and the map grows between two looks.
                paid = await guard.within(states.until(lambda s: s.revenue > 0 and s.moves > 0), timeout_s=30.0,
                                          what="r1 moving and paid")
                assert not paid.stopped, paid.stop_reason
                summary = await _summary(watcher)
                assert summary.accepted > 0 and summary.revenue.get("r1", 0.0) > 0.0, summary
                mapped_before = mapped_after = await _mapped_cells(watcher)
                while mapped_after <= mapped_before:
                    revenue = states.latest.revenue
                    await guard.within(states.until(lambda s, r=revenue: s.revenue > r), timeout_s=20.0,
                                       what=f"revenue above {revenue:.1f} (map stuck at {mapped_after} cells)")
                    mapped_after = await _mapped_cells(watcher)

                async with bus("r1") as intruder, bus("r2") as r2:
                    # r1's credentials ask on none of r2's keys; r2's reach the very same services.
                    others = [k.replace("*", "w1") for k in acl.robot_requests("r2") if "r2" in k.split("/")]
                    assert keys.map_sync("r2") in others
                    for key in others:
                        assert await guard.within(_reaches(r2, key), timeout_s=ASK_S + 5, what=f"r2 on {key}")
                        assert not await guard.within(_reaches(intruder, key), timeout_s=ASK_S + 5,
                                                      what=f"r1 on {key}"), f"r1's credentials reached {key}"

                    # r1's credentials publish on r2's keys in vain: the forged samples, sent first,
                    # never arrive; r1's own, sent after them on the same link, does.
                    heard = Heard(watcher, keys.ALL_ROBOT_STATES, keys.ALL_LOOP_CLOSES)
                    await guard.within(wait_routed(intruder, keys.robot_loop_close("r1"), "subscriber"),
                                       timeout_s=START_S, what="the watcher's subscription")
                    sentinel = (keys.robot_loop_close("r1"), f"r1's own {uuid.uuid4().hex}".encode())
                    for forged in (keys.robot_state("r2"), keys.robot_loop_close("r2")):
                        intruder.session.put(intruder.key(forged), b"forged by r1")
                    intruder.session.put(intruder.key(sentinel[0]), sentinel[1])
                    samples = await guard.within(heard.until(sentinel, timeout_s=10.0), timeout_s=15.0,
                                                 what="r1's own sample")
                    assert not [key for key, _ in samples if "r2" in key.split("/")], samples

                    # r1's credentials cannot serve a service's key: a queryable on map/summary goes unheard.
                    async def forged_summary(_key: str, _request: object) -> Ack:
                        return Ack(detail="forged by r1")

                    intruder.queryable(keys.MAP_SUMMARY, forged_summary)
                    # Asked after the declaration on the same link: once answered, the router has handled it.
                    await intruder.ask(keys.TEAM, Ack(), expected=TeamState, timeout_s=ASK_S)
                    replies = await watcher.ask_all(keys.MAP_SUMMARY, Ack(), timeout_s=ASK_S)
                    assert [type(r) for r in replies] == [MapSummary], replies
                    assert replies[0].accepted >= summary.accepted

                assert not states.latest.stopped, states.latest.stop_reason
                await guard.stop("r1", "coalition-arbiter", "w1", "map-aggregator", "world", "router")
    assert not guard.tracebacks(), "\n".join(guard.tracebacks())
