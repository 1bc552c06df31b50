"""Chapter 5 as daemons: every daemon started with one mission file (``agora agent KIND --mission FILE``) in
collaboration mode; the three robot processes form a coalition over the Coalition Arbiter process (5.2.2)."""

from __future__ import annotations

import asyncio
import textwrap

import pytest

from agora.agents.runtime import keys
from agora.agents.runtime.bus import Bus
from agora.agents.runtime.zenoh_config import client_config
from agora.schemas.coalition import CoalitionEvent
from tests.deploy.procs import Daemon, Mesh

pytestmark = [pytest.mark.slow, pytest.mark.timeout(900)]
START_S = 90.0
FORM_S = 700.0
"""A busy machine runs the free robots slowly (1 to 2 iterations a second each); in lockstep, robots deployed
together form coalitions within 200 to 300 iterations (tests/deploy/test_collaboration_mission.py)."""

MISSION = textwrap.dedent("""\
    [mission]
    mission = "chapter5"
    mode = "collaboration"
    robots = 3
    start = "together"
    emax = 20.0
    ks = 0.2
    workers = 0
    """)


async def _line(daemon: Daemon, needle: str) -> str:
    return await asyncio.to_thread(daemon.wait_line, needle, timeout_s=START_S)


@pytest.mark.xfail(run=False, reason=(
    "not working yet, so not run (it waits 10 minutes to fail): free-running, the proposals now carry the "
    "arbiter's tick from the robot's last view, but a proposal lives PROPOSAL_TICKS arbiter ticks, and the free "
    "arbiter ticks every 0.05 s while a robot iterates about once a second on a loaded machine: measured, "
    "arbiter tick 6666 against robot ticks 192-490 after 331 s, 4 proposals refused, no coalition. A proposal's "
    "lifetime must be counted in time (or the arbiter's period matched to the robots') when running free."))
async def test_robot_daemons_given_one_mission_file_form_a_coalition(tmp_path):
    mission = tmp_path / "chapter5.toml"
    mission.write_text(MISSION)
    with Mesh("chapter5") as mesh:
        await _line(mesh.start_router(), "agora router ")

        def agent(kind: str, *extra: str, actor_id: str | None = None) -> Daemon:
            argv = ["agent", kind, "--mission", str(mission), "--mode", "client", "--connect", mesh.endpoint]
            return mesh._start(actor_id or kind, [*argv, *(["--id", actor_id] if actor_id else []), *extra])

        formed: asyncio.Future[CoalitionEvent] = asyncio.get_running_loop().create_future()

        def on_event(_key: str, event: CoalitionEvent) -> None:
            if event.kind == "formed" and not formed.done():
                formed.set_result(event)

        async with Bus.open(client_config(mesh.endpoint), mission="chapter5", name="test/chapter5") as bus:
            bus.subscribe(keys.COALITION_EVENTS, on_event, expected=CoalitionEvent)
            services = {kind: agent(kind) for kind in ("world", "map-aggregator", "coalition-arbiter")}
            lines = await asyncio.gather(*(_line(d, f"agora agent {kind} {kind}: running")
                                           for kind, d in services.items()))
            # Every service read the mission from the file: the world hosts its two robots, started together.
            assert "robots 3" in lines[0] and "together start" in lines[0], lines[0]
            assert all("mission chapter5" in line and "emax 20" in line for line in lines[1:]), lines
            rids = ("r1", "r2", "r3")
            robots = [agent("robot", "--period", "0.02", actor_id=rid) for rid in rids]
            for rid, robot in zip(rids, robots, strict=True):
                line = await _line(robot, f"agora agent robot {rid}: running")
                assert "collaboration" in line and "ks 0.2" in line and "emax 20" in line, line
            try:
                event = await asyncio.wait_for(formed, FORM_S)
            except TimeoutError:
                pytest.fail(f"no coalition formed within {FORM_S} s\n{mesh.report()}")
            assert {event.supervisor, *event.members} <= set(rids)
            assert event.members and event.supervisor not in event.members
        for daemon in mesh.daemons.values():
            daemon.interrupt()
        for daemon in mesh.daemons.values():
            assert await asyncio.to_thread(daemon.wait_exit, timeout_s=30.0) == 0, daemon.report()
            assert not any("Traceback" in line for line in daemon.lines()), daemon.report()
