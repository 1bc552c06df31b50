"""The profit requests a real mission's robots make, for benches that time calculate_profit on them."""

from __future__ import annotations

import agora.agents.robot as robot_module
from agora.deploy.mission import MissionConfig, run_mission
from agora.schemas.compute import ProfitRequest


async def captured_requests(cfg: MissionConfig) -> list[ProfitRequest]:
    """Run the mission, keeping every request a robot evaluates, in order."""
    captured: list[ProfitRequest] = []
    original = robot_module.RobotActor._evaluate

    async def capturing(self, request):  # noqa: ANN001, ANN202 - stands in for RobotActor._evaluate
        captured.append(request)
        return await original(self, request)

    robot_module.RobotActor._evaluate = capturing
    try:
        await run_mission(cfg)
    finally:
        robot_module.RobotActor._evaluate = original
    return captured
