"""Operating a mesh of daemons: `agora status`, heartbeats, worker pools, starting before the router.

Real processes on loopback: the tests read what an operator reads (the status command's JSON,
the daemons' stderr) and kill what an operator's bad day kills.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import uuid
from collections.abc import Callable
from typing import Any

import pytest

from tests.deploy.procs import REPO, Mesh

pytestmark = pytest.mark.slow

START_S = 30.0
"""Deadline for a daemon to print a line it is waited for (imports and a session on 2 busy cores)."""


def status(mesh: Mesh) -> list[dict[str, Any]]:
    """What `agora status --json` says of the mesh, run as an operator would."""
    done = subprocess.run([sys.executable, "-m", "agora.deploy.cli", "status", "--json", "--mission", mesh.mission,
                           "--connect", mesh.endpoint, "--timeout", "5"],
                          cwd=REPO, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


def figures(entries: list[dict[str, Any]], kind: str, actor_id: str) -> dict[str, float]:
    (entry,) = [e for e in entries if (e["kind"], e["id"]) == (kind, actor_id)]
    assert entry["stats"] is not None, entry
    return entry["stats"]["figures"]


def until_status(mesh: Mesh, predicate: Callable[[list[dict[str, Any]]], bool], *, what: str,
                 tries: int = 60) -> list[dict[str, Any]]:
    """Ask `agora status` again until ``predicate`` holds (each ask takes its own time: no sleeping)."""
    for _ in range(tries):
        entries = status(mesh)
        if predicate(entries):
            return entries
    pytest.fail(f"{what}: not after {tries} status calls\n{mesh.report()}")


def _start_mission(mesh: Mesh, *, workers: tuple[str, ...]) -> None:
    mesh.start_router().wait_line("agora router ", timeout_s=START_S)
    started = [mesh.start_agent("world", "--robots", "1"), mesh.start_agent("map-aggregator"),
               *(mesh.start_agent("worker", actor_id=w) for w in workers)]
    for daemon in started:
        daemon.wait_line(": running", timeout_s=START_S)
    until_status(mesh, lambda e: {(x["kind"], x["id"]) for x in e} >= {("map-aggregator", "map-aggregator"),
                                                                         ("world", "world")},
                 what="the services listed")
    mesh.start_agent("robot", "--period", "0.02", actor_id="r1").wait_line("robot r1: running", timeout_s=START_S)


@pytest.mark.timeout(180)
def test_status_lists_every_actor_and_a_robot_shares_its_work_and_leaves_a_killed_worker() -> None:
    with Mesh(f"ops-{os.getpid()}-{uuid.uuid4().hex[:8]}") as mesh:
        _start_mission(mesh, workers=("w1", "w2"))
        # Both workers serve the one robot: its requests of a decision go out together.
        entries = until_status(mesh, lambda e: all(figures(e, "worker", w)["served"] > 0 for w in ("w1", "w2")),
                               what="both workers serving r1")
        kinds = {(e["kind"], e["id"]) for e in entries}
        assert kinds >= {("robot", "r1"), ("worker", "w1"), ("worker", "w2"), ("map-aggregator", "map-aggregator"),
                         ("world", "world")}, kinds
        robot = figures(entries, "robot", "r1")
        assert robot["asked/w1"] > 0 and robot["asked/w2"] > 0 and robot["tick"] > 0

        os.kill(mesh.daemons["w2"].pid, signal.SIGKILL)
        assert mesh.daemons["w2"].wait_exit(timeout_s=10.0) == -signal.SIGKILL
        gone = until_status(mesh, lambda e: ("worker", "w2") not in {(x["kind"], x["id"]) for x in e} and
                            figures(e, "robot", "r1")["workers_live"] == 1, what="w2 gone from the mesh and r1")
        asked_of_dead = figures(gone, "robot", "r1")["asked/w2"]
        served_w1 = figures(gone, "worker", "w1")["served"]

        later = until_status(mesh, lambda e: figures(e, "worker", "w1")["served"] > served_w1 + 20,
                             what="w1 serving on")
        assert figures(later, "robot", "r1")["asked/w2"] == asked_of_dead   # never asked again once gone
        assert figures(later, "robot", "r1")["tick"] > figures(gone, "robot", "r1")["tick"]   # the mission goes on
        assert not [d.report() for d in mesh.daemons.values() if any("Traceback" in x for x in d.lines())]


@pytest.mark.timeout(120)
def test_a_daemon_started_before_its_router_waits_for_it_and_then_reports_a_heartbeat() -> None:
    with Mesh(f"ops-{os.getpid()}-{uuid.uuid4().hex[:8]}") as mesh:
        worker = mesh.start_agent("worker", "--heartbeat", "0.5", actor_id="w1")
        worker.wait_line("cannot reach the mesh", timeout_s=START_S)
        worker.wait_line("try 2,", timeout_s=START_S)              # it keeps trying, a line a try
        mesh.start_router().wait_line("agora router ", timeout_s=START_S)
        worker.wait_line("worker w1: running", timeout_s=START_S)
        beat = worker.wait_line("worker w1: up ", timeout_s=START_S)
        assert "served 0" in beat and "errors none" in beat, beat
        assert not any("Traceback" in line for line in worker.lines()), worker.report()
        worker.interrupt()
        assert worker.wait_exit(timeout_s=10.0) == 0, worker.report()
