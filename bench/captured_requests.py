"""The profit requests a real mission's robots make, for benches that time calculate_profit on them."""

from __future__ import annotations

from agora.agents.robot.worker_pool import WorkerPool
from agora.deploy.mission import MissionConfig, run_mission
from agora.schemas.compute import ProfitRequest


async def captured_requests(cfg: MissionConfig) -> list[ProfitRequest]:
    """Run the mission, keeping every request a robot evaluates, in order."""
    captured: list[ProfitRequest] = []
    original = WorkerPool.evaluate_all

    async def capturing(self, requests):  # noqa: ANN001, ANN202 - stands in for WorkerPool.evaluate_all
        captured.extend(requests)
        return await original(self, requests)

    WorkerPool.evaluate_all = capturing
    try:
        await run_mission(cfg)
    finally:
        WorkerPool.evaluate_all = original
    return captured
