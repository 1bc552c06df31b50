"""The simulated driver: asks the world actor over the bus (4.2.1).

It reads exactly what a real driver would (a footprint scan from the ideal
sensor or a camera frame, a compass heading, the odometry of the last move with
a bumper flag), never the true pose, and publishes the readings on
``robots/{rid}/sensors/*`` for the recorder.
"""

from __future__ import annotations

import asyncio

from agora.agents.runtime import keys
from agora.agents.runtime.transport import Bus, BusError, NoResponder
from agora.drivers.base import DriverError, Readings
from agora.robot_core.geometry import Pose
from agora.robot_core.motion import Move
from agora.schemas.common import Ack
from agora.schemas.sim import CaptureReply, CaptureRequest, MoveRequest, SpawnReply, SpawnRequest
from agora.robot_core.wire import pose_of


SPAWN_RETRY_S = 0.05
"""Pause between spawn requests while no world answers."""


class SimDriver:
    def __init__(self, bus: Bus, rid: str, *, timeout_s: float = 5.0) -> None:
        self.bus = bus
        self.rid = rid
        self.timeout_s = timeout_s

    async def start(self) -> tuple[Pose, int, float]:
        """Spawn in the world; a world not reachable yet (its queryable still being routed, or
        its daemon still starting) is asked again until ``timeout_s`` has passed."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + self.timeout_s
        while True:
            try:
                reply = await self.bus.ask(keys.world_request(self.rid, "spawn"), SpawnRequest(rid=self.rid),
                                           expected=SpawnReply, timeout_s=max(deadline - loop.time(), 0.1))
                return pose_of(reply.pose), reply.env_cells, reply.cell_m
            except NoResponder as exc:
                if loop.time() >= deadline:
                    raise DriverError(f"{self.rid}: the world did not spawn the robot: {exc}") from exc
                await asyncio.sleep(SPAWN_RETRY_S)
            except BusError as exc:
                raise DriverError(f"{self.rid}: the world did not spawn the robot: {exc}") from exc

    async def sense(self, tick: int) -> Readings:
        try:
            reply = await self.bus.ask(keys.world_request(self.rid, "capture"),
                                       CaptureRequest(rid=self.rid, tick=tick),
                                       expected=CaptureReply, timeout_s=self.timeout_s)
        except BusError as exc:
            raise DriverError(f"{self.rid}: capture failed: {exc}") from exc
        if reply.scan is not None:
            self.bus.publish(keys.robot_sensor(self.rid, "footprint"), reply.scan)
        if reply.frame is not None:
            self.bus.publish(keys.robot_sensor(self.rid, "camera"), reply.frame)
        self.bus.publish(keys.robot_sensor(self.rid, "compass"), reply.compass)
        self.bus.publish(keys.robot_sensor(self.rid, "odometry"), reply.odometry)
        return Readings(scan=reply.scan, compass=reply.compass, odometry=reply.odometry, frame=reply.frame,
                        sightings=list(reply.sightings))

    async def act(self, tick: int, move: Move) -> None:
        request = MoveRequest(rid=self.rid, tick=tick, kind=move.kind, direction=move.direction,
                              burst_us=move.burst_us)
        try:
            await self.bus.ask(keys.world_request(self.rid, "move"), request, expected=Ack, timeout_s=self.timeout_s)
        except BusError as exc:
            raise DriverError(f"{self.rid}: move failed: {exc}") from exc
