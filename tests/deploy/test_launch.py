"""`agora up PLAN.toml`: a launch plan's actors start, are restarted when they fail, and all stop on Ctrl-C."""

from __future__ import annotations

import os
import signal
import uuid
from pathlib import Path

import pytest

from agora.agents.runtime.ports import free_loopback_endpoint
from agora.deploy.launch import PlanError, choose_host, load_plan
from tests.deploy.procs import Daemon

SHIPPED = Path(__file__).resolve().parents[2] / "deploy" / "plans"
START_S = 60.0
"""Deadline for the plan's actors to come up (each is a Python process importing numpy and Zenoh)."""


def test_the_shipped_plans_read_and_place_every_actor_on_a_named_host():
    local = load_plan(SHIPPED / "local.toml")
    assert local.hosts == ["local"]
    names = [a.name for a in local.on_host("local")]
    assert names[0] == "router" and names[-4:] == ["r1", "r2", "r3", "r4"]     # robots start last
    assert {"world", "map-aggregator", "coalition-arbiter", "w1", "w2", "recorder"} <= set(names)
    three = load_plan(SHIPPED / "three-hosts.toml")
    assert three.hosts == ["robots", "site", "workers"]
    # Every actor is given the plan's mission file, so all of them run one mission (named by the file).
    assert (local.mission, three.mission) == ("sim", "lab")
    for plan, file in ((local, "default.toml"), (three, "lab.toml")):
        for actor in plan.actors:
            if actor.kind != "router":
                given = Path(actor.argv[actor.argv.index("--mission") + 1])
                assert given == (SHIPPED.parent / "missions" / file).resolve(), actor
    assert [a.name for a in three.on_host("workers")] == ["w1", "w2"]
    with pytest.raises(PlanError, match="--host"):
        choose_host(three, None)
    with pytest.raises(PlanError, match="no actors on host 'moon'"):
        choose_host(three, "moon")


@pytest.mark.parametrize("text, complaint", [
    ('[[actors]]\nkind = "robut"\nhost = "a"\n', "kind must be one of"),
    ('[[actors]]\nkind = "robot"\n', "host must name"),
    ('[[actors]]\nkind = "robot"\nhost = "a"\n', "connect = ENDPOINT"),
    ('[plan]\nconnect = "tcp/127.0.0.1:1"\n[[actors]]\nkind = "worker"\nhost = "a"\nrestart = "always"\n',
     "restart must be one of"),
    ('[plan]\nconnect = "tcp/127.0.0.1:1"\n[[actors]]\nkind = "worker"\nids = ["w1", "w1"]\nhost = "a"\n',
     "named twice"),
    ('[plan]\nconect = "x"\n', "unknown keys"),
    ('[plan]\nmission = "none.toml"\n', "cannot read the mission file"),
])
def test_a_bad_plan_is_refused_naming_the_entry(tmp_path, text, complaint):
    plan = tmp_path / "plan.toml"
    plan.write_text(text)
    with pytest.raises(PlanError, match=complaint):
        load_plan(plan)


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_up_starts_the_plan_restarts_a_killed_actor_and_stops_everything_on_ctrl_c(tmp_path):
    endpoint = free_loopback_endpoint()
    mission = f"up-{os.getpid()}-{uuid.uuid4().hex[:6]}"
    plan = tmp_path / "plan.toml"
    plan.write_text(f"""
[plan]
mission = "{mission}"
connect = "{endpoint}"

[[actors]]
kind = "router"
host = "here"
listen = "{endpoint}"

[[actors]]
kind = "world"
host = "here"

[[actors]]
kind = "map-aggregator"
host = "here"

[[actors]]
kind = "worker"
ids = ["w1"]
host = "here"
args = {{ heartbeat = 0 }}

[[actors]]
kind = "robot"
ids = ["r1"]
host = "here"
args = {{ period = 0.05 }}
""")
    up = Daemon("up", ["up", str(plan), "--grace", "15"])
    try:
        up.wait_line("[r1] agora agent robot r1: running", timeout_s=START_S, which="stdout")
        for name in ("router", "world", "map-aggregator", "w1"):
            assert any(line.startswith(f"[{name}] ") for line in up.lines("stdout")), up.report()

        worker_pid = _child_pid(up, "worker", "w1")
        os.kill(worker_pid, signal.SIGKILL)
        up.wait_line("[w1] exited with code -9; restarting", timeout_s=START_S, which="stdout")
        running = [line for line in up.lines("stdout") if line.startswith("[w1] agora agent worker w1: running")]
        while len(running) < 2:  # the restarted worker comes up again
            up.wait_line("[w1] agora agent worker w1: running", timeout_s=START_S, which="stdout")
            running = [line for line in up.lines("stdout") if line.startswith("[w1] agora agent worker w1: running")]
        children = _children(up.pid)
        assert len(children) == 5, children

        up.interrupt()
        assert up.wait_exit(timeout_s=40.0) == 0, up.report()
        assert not [pid for pid in children if _alive(pid)], "a child outlived `agora up`"
        assert not any("Traceback" in line for line in up.lines("stdout")), up.report()
    finally:
        for pid in _children(up.pid):
            os.kill(pid, signal.SIGKILL)
        up.close()


def _children(pid: int) -> list[int]:
    """The processes whose parent is ``pid`` (Linux /proc)."""
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid and fields[0] != "Z":
                out.append(int(entry.name))
    return sorted(out)


def _child_pid(up: Daemon, kind: str, actor_id: str) -> int:
    for pid in _children(up.pid):
        cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        if b"agent" in cmdline and kind.encode() in cmdline and actor_id.encode() in cmdline:
            return pid
    raise AssertionError(f"no {kind} {actor_id} among the children of {up.pid}")


def _alive(pid: int) -> bool:
    """The process still runs (`agora up` has reaped every child it waited for: none is left, not even a zombie)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"
