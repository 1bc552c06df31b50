"""A stand-in robot as a process of its own, for the conductor's liveliness tests.

``python tests/sim/clock_robot.py ENDPOINT MISSION RID`` holds ``alive/robot/RID``
and answers every ``clock/tick`` with ``clock/done/RID``, as a robot's clock does;
it prints ``ready`` once the token and the subscription are declared and runs
until it is killed (or stopped with SIGTERM/SIGINT).
"""

from __future__ import annotations

import asyncio
import sys

from agora.agents.runtime import keys
from agora.agents.runtime.bus import Bus
from agora.agents.runtime.signals import until_stop_signal
from agora.agents.runtime.zenoh_config import client_config
from agora.schemas.common import ClockDone, ClockTick


async def main(endpoint: str, mission: str, rid: str) -> None:
    bus = Bus.open(client_config(endpoint), mission=mission, name=rid)
    try:
        def on_tick(_key: str, tick: ClockTick) -> None:
            bus.publish(keys.clock_done(rid), ClockDone(actor=rid, tick=tick.tick))

        bus.subscribe(keys.CLOCK_TICK, on_tick, expected=ClockTick)
        bus.declare_token(keys.alive("robot", rid))
        await until_stop_signal(lambda: print("ready", flush=True))
    finally:
        bus.close()


if __name__ == "__main__":
    asyncio.run(main(*sys.argv[1:4]))
