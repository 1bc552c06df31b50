"""A mission across three hosts: Linux network namespaces joined by veth pairs stand in for machines.

The site host runs the router, the robot host the world, the aggregator and a robot, the worker
host a compute worker; each host runs `agora up PLAN --host NAME`, as on real machines. The worker
host's served count rises; when its link is cut the robot falls back to computing alone within the
liveliness lease (1 s here), and when the link comes back the robot uses the worker again.

The hosts' addresses are in 198.18.0.0/15 (set aside for testing networks), on a bridge inside the
site namespace: nothing leaves the machine.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest

from tests.deploy.procs import REPO, Daemon

pytestmark = pytest.mark.slow

START_S = 90.0
LEASE_MS = 1000
HOSTS = {"site": "198.18.7.1", "robots": "198.18.7.2", "workers": "198.18.7.3"}


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, text=True, timeout=30)


def _can_make_namespaces() -> str:
    if shutil.which("ip") is None:
        return "the ip command (iproute2) is not installed"
    if os.geteuid() != 0:
        return "network namespaces need root"
    probe = f"agora-probe-{os.getpid()}"
    try:
        _ip("netns", "add", probe)
    except subprocess.CalledProcessError as exc:
        return f"cannot make a network namespace: {exc.stderr.strip()}"
    _ip("netns", "del", probe)
    return ""


@contextmanager
def three_hosts() -> Iterator[dict[str, str]]:
    """Namespaces site, robots, workers on one bridge; yields host name -> namespace name."""
    tag = uuid.uuid4().hex[:6]
    names = {host: f"agora-{tag}-{host}" for host in HOSTS}
    try:
        for ns in names.values():
            _ip("netns", "add", ns)
            _ip("-n", ns, "link", "set", "lo", "up")
        site = names["site"]
        _ip("-n", site, "link", "add", "br0", "type", "bridge")
        _ip("-n", site, "addr", "add", f"{HOSTS['site']}/24", "dev", "br0")
        _ip("-n", site, "link", "set", "br0", "up")
        for host in ("robots", "workers"):
            port = f"v{host[0]}{tag}"
            _ip("link", "add", port, "netns", site, "type", "veth", "peer", "name", "eth0", "netns", names[host])
            _ip("-n", site, "link", "set", port, "master", "br0", "up")
            _ip("-n", names[host], "addr", "add", f"{HOSTS[host]}/24", "dev", "eth0")
            _ip("-n", names[host], "link", "set", "eth0", "up")
        yield names
    finally:
        for ns in names.values():
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=30)


PLAN = """
[plan]
mission = "{mission}"
connect = "tcp/{site}:7447"

[[actors]]
kind = "router"
host = "site"
listen = "tcp/0.0.0.0:7447"
args = {{ cfg = "transport/link/tx/lease:{lease}" }}

[[actors]]
kind = "world"
host = "robots"
args = {{ cfg = "transport/link/tx/lease:{lease}" }}

[[actors]]
kind = "map-aggregator"
host = "robots"
args = {{ cfg = "transport/link/tx/lease:{lease}" }}

[[actors]]
kind = "robot"
ids = ["r1"]
host = "robots"
args = {{ period = 0.05, cfg = "transport/link/tx/lease:{lease}" }}

[[actors]]
kind = "worker"
ids = ["w1"]
host = "workers"
args = {{ cfg = "transport/link/tx/lease:{lease}" }}
"""


def _status(site_ns: str, mission: str) -> list[dict[str, Any]]:
    done = subprocess.run(["ip", "netns", "exec", site_ns, sys.executable, "-m", "agora.deploy.cli", "status",
                           "--json", "--mission", mission, "--connect", "tcp/127.0.0.1:7447", "--timeout", "3"],
                          cwd=REPO, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


def _robot(entries: list[dict[str, Any]]) -> dict[str, float]:
    found = [e for e in entries if (e["kind"], e["id"]) == ("robot", "r1") and e["stats"]]
    return found[0]["stats"]["figures"] if found else {}


def _served(entries: list[dict[str, Any]]) -> float:
    found = [e for e in entries if (e["kind"], e["id"]) == ("worker", "w1") and e["stats"]]
    return found[0]["stats"]["figures"]["served"] if found else -1.0


def _until(site_ns: str, mission: str, predicate: Callable[[list[dict[str, Any]]], bool], what: str,
           ups: list[Daemon], tries: int = 60) -> list[dict[str, Any]]:
    for _ in range(tries):  # each status call takes its own time: no sleeping
        entries = _status(site_ns, mission)
        if predicate(entries):
            return entries
    pytest.fail(f"{what}: not after {tries} status calls\n" + "\n".join(u.report() for u in ups))


@pytest.mark.timeout(400)
def test_a_worker_host_serves_robots_on_another_host_and_its_cut_link_is_survived(tmp_path: Path) -> None:
    reason = _can_make_namespaces()
    if reason:
        pytest.skip(reason)
    mission = f"hosts-{uuid.uuid4().hex[:6]}"
    plan = tmp_path / "plan.toml"
    plan.write_text(PLAN.format(mission=mission, site=HOSTS["site"], lease=LEASE_MS))
    with three_hosts() as ns:
        ups = [Daemon(host, ["up", str(plan), "--host", host], wrapper=["ip", "netns", "exec", ns[host]])
               for host in ("site", "workers", "robots")]
        try:
            for up, line in zip(ups, ("[router] agora router", "[w1] agora agent worker w1: running",
                                      "[r1] agora agent robot r1: running"), strict=True):
                up.wait_line(line, timeout_s=START_S, which="stdout")
            served = _until(ns["site"], mission, lambda e: _served(e) > 0 and _robot(e).get("asked/w1", 0) > 0,
                            "the worker host serving the robot", ups)
            assert _robot(served)["workers_live"] == 1

            _ip("-n", ns["workers"], "link", "set", "eth0", "down")   # the worker host's cable is pulled
            cut = _until(ns["site"], mission, lambda e: _robot(e).get("workers_live") == 0,
                         "the robot hearing the worker is gone", ups)
            alone = _until(ns["site"], mission,
                           lambda e: _robot(e)["computed_locally"] > _robot(cut)["computed_locally"] + 5,
                           "the robot computing alone", ups)
            assert _robot(alone)["tick"] > _robot(cut)["tick"]           # it went on exploring
            assert _robot(alone)["asked/w1"] <= _robot(cut)["asked/w1"] + 2 * 2   # at most one window in the air

            _ip("-n", ns["workers"], "link", "set", "eth0", "up")     # and plugged back in
            back = _until(ns["site"], mission, lambda e: _robot(e).get("workers_live") == 1 and
                          _robot(e)["asked/w1"] > _robot(alone)["asked/w1"], "the robot using the worker again", ups)
            assert _served(back) > _served(served)
        finally:
            for up in reversed(ups):
                up.interrupt()
            codes = [up.wait_exit(timeout_s=40.0) for up in reversed(ups)]
            for up in ups:
                up.close()
        assert codes == [0, 0, 0], "\n".join(u.report() for u in ups)
