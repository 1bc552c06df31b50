"""A test that overruns its timeout fails, even when the timeout lands inside an asyncio task.

pytest-timeout raises its failure wherever the main thread is. In a whole mission that is
usually inside some actor's task, which asyncio ends with it, and the test went on waiting,
idle, for the actor it killed: the suite hung for good (tests/conftest.py raises it again).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PROBE = '''
import asyncio
import pytest


@pytest.mark.timeout(2)
def test_a_mission_whose_busy_actor_takes_the_timeout():
    async def actor():
        while True:
            sum(range(200_000))  # busy: the timeout lands in this task, and asyncio ends the task with it
            await asyncio.sleep(0)

    async def mission():
        asyncio.get_running_loop().create_task(actor())
        await asyncio.Event().wait()  # what the mission waits on never comes

    asyncio.run(mission())
'''


@pytest.mark.slow
def test_a_timeout_an_asyncio_task_swallowed_still_fails_the_test(tmp_path: Path) -> None:
    (tmp_path / "conftest.py").write_text("from tests.conftest import pytest_timeout_set_timer  # noqa: F401\n")
    (tmp_path / "test_probe.py").write_text(PROBE)
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "test_probe.py"],
                          cwd=tmp_path, env={**os.environ, "PYTHONPATH": str(REPO)}, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "1 failed" in proc.stdout and "Timeout" in proc.stdout
