"""The profit requests a real mission's robots make, for benches that time calculate_profit on them."""

from __future__ import annotations

from agora.agents.worker_pool import WorkerPool
from agora.deploy.mission import MissionConfig, run_mission
from agora.schemas.compute import ProfitRequest


async def captured_requests(cfg: MissionConfig) -> list[ProfitRequest]:
    """Run the mission, keeping every request a robot evaluates, in order."""
    captured: list[ProfitRequest] = []
    original = WorkerPool.evaluate

    async def capturing(self, request):  # noqa: ANN001, ANN202 - stands in for WorkerPool.evaluate
        captured.append(request)
        return await original(self, request)

    WorkerPool.evaluate = capturing
    try:
        await run_mission(cfg)
    finally:
        WorkerPool.evaluate = original
    return captured
