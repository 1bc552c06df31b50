"""A robot's worker pool (4.2.2): requests go out together, spread over the live workers; a worker
whose token goes is never asked again and what it held is asked elsewhere; a silent one is benched."""

from __future__ import annotations

import asyncio
import dataclasses

import pytest

from agora.agents.runtime import keys
from agora.agents.worker import Worker
from agora.agents.worker_pool import WorkerPool
from agora.robot_core.behaviours.local_area_exploration import LocalAreaExploration
from agora.schemas.ops import ActorStats
from agora.schemas.common import Ack
from agora.schemas.compute import ProfitReply
from tests.agents.test_worker import _request

pytestmark = [pytest.mark.timeout(30), pytest.mark.usefixtures("asyncio_debug")]


def _local(request):
    return LocalAreaExploration().calculate_profit(request)


async def _started(worker: Worker) -> asyncio.Task[None]:
    task = asyncio.get_running_loop().create_task(worker.run())
    await asyncio.wait_for(worker.started.wait(), 10)
    return task


async def _until_live(pool: WorkerPool, wids: set[str]) -> None:
    while pool.live != wids:
        await asyncio.sleep(0)  # the liveliness samples arrive on the loop: let them in


async def test_the_requests_of_one_decision_are_shared_by_two_workers_and_answered_as_locally(open_bus):
    workers = [Worker(open_bus(f"worker/{w}"), w) for w in ("w1", "w2")]
    tasks = [await _started(w) for w in workers]
    pool = WorkerPool(open_bus("robot/r1"), timeout_s=10.0, local=_local)
    pool.watch()
    await asyncio.wait_for(_until_live(pool, {"w1", "w2"}), 10)
    requests = [_request(seed) for seed in range(8)]

    replies = await pool.evaluate_all(requests)

    assert [dataclasses.replace(r, worker="") for r in replies] == [_local(r) for r in requests]
    assert {r.worker for r in replies} == {"w1", "w2"}        # both did some of it
    assert pool.asked["w1"] + pool.asked["w2"] == 8 and pool.retried == 0
    assert workers[0].served + workers[1].served == 8 and pool.computed_locally == 0
    for worker in workers:
        worker.stop()
    await asyncio.gather(*tasks)


async def test_a_worker_whose_token_goes_is_left_at_once_and_what_it_held_is_answered_elsewhere(open_bus):
    frozen_bus = open_bus("worker/w9")
    held = asyncio.Event()

    async def take_and_never_answer(_key, _request):
        held.set()
        await asyncio.Event().wait()

    frozen_bus.queryable(keys.compute_profit("w9"), take_and_never_answer)
    frozen_bus.declare_token(keys.alive("worker", "w9"))
    pool = WorkerPool(open_bus("robot/r1"), timeout_s=600.0, local=_local)  # its deadline never comes
    pool.watch()
    await asyncio.wait_for(_until_live(pool, {"w9"}), 10)

    pending = asyncio.ensure_future(pool.evaluate(_request(3)))
    await asyncio.wait_for(held.wait(), 10)  # the request has reached the frozen worker
    frozen_bus.close()  # its token goes, as when its process is killed

    reply = await asyncio.wait_for(pending, 10)  # long before the 600 s deadline
    assert reply == _local(_request(3)) and pool.computed_locally == 1 and pool.retried == 1
    assert await pool.evaluate(_request(4)) == _local(_request(4))
    assert pool.asked["w9"] == 1                               # never asked again once gone


async def test_a_silent_worker_is_benched_and_not_asked_again_for_a_while(open_bus):
    silent = open_bus("worker/w8")
    silent.queryable(keys.compute_profit("w8"), lambda _key, _request: asyncio.Event().wait())
    silent.declare_token(keys.alive("worker", "w8"))
    pool = WorkerPool(open_bus("robot/r1"), timeout_s=0.3, local=_local, bench_s=600.0)
    pool.watch()
    await asyncio.wait_for(_until_live(pool, {"w8"}), 10)

    first = [await pool.evaluate(_request(seed)) for seed in range(3)]

    assert first == [_local(_request(seed)) for seed in range(3)]
    assert pool.asked["w8"] == 1 and pool.computed_locally == 3   # one timeout, then benched


async def test_every_actor_answers_its_stats(open_bus):
    worker = Worker(open_bus("worker/w1"), "w1")
    task = await _started(worker)
    asker = open_bus("ops")
    await asker.ask(keys.compute_profit("w1"), _request(1), expected=ProfitReply, timeout_s=10.0)
    stats = await asker.ask(keys.stats("worker", "w1"), Ack(), expected=ActorStats, timeout_s=10.0)
    assert (stats.kind, stats.id) == ("worker", "w1")
    assert stats.figures["served"] == 1.0 and stats.messages_in >= 2 and stats.uptime_s > 0
    worker.stop()
    await task
