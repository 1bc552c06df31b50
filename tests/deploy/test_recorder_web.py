"""The recorder daemon's live web viewer, as a user sees it: ``agora agent recorder --web 0`` joins a running
mission; a real headless Chromium opening the URL it prints draws the mission's floor, and a Rerun client
reading the viewer's data stream gets the shared map and the robot's poses, scans, compass and odometry.

Chromium draws into a canvas, so the check is on a screenshot's pixels (saved as ``viewer.png`` beside the
test's files): the floor is logged in light grey (230, agents/recording.py), which a Rerun welcome page
lacks over any large area. The viewer runs on the CPU there (SwiftShader) and on a busy machine draws
minutes behind the data, so what the stream carries is read back over gRPC (``rerun --save``) as well.
"""

from __future__ import annotations

import os
import select
import subprocess
import time
from pathlib import Path
from urllib.parse import unquote

import cv2
import numpy as np
import pytest

from agora.agents.recording import _rerun_cli, read_entity_paths
from tests.deploy.chromium import Chromium, chromium_binary
from agora.agents.runtime.ports import free_loopback_port
from tests.deploy.procs import Mesh

pytestmark = [pytest.mark.slow, pytest.mark.timeout(900),
              pytest.mark.skipif(chromium_binary() is None,
                                 reason="no Chromium on PATH (apt-get install chromium) to load the web viewer in")]
START_S = 90.0
DRAWN_S = 600.0
"""Software rendering on a shared machine: loading the viewer's wasm bundle alone can take a minute."""
FLOOR_RGB = (230, 230, 230)
DRAWN_SHARE = 0.05
"""Of the screenshot's pixels: the floor drawn in the viewer's main view covers far more (about 20 %)."""
STREAMED = {"world/truth_floor", "world/map", "robots/r1/pose/estimated", "robots/r1/sensors/footprint",
            "robots/r1/sensors/compass"}
"""What a viewer of the mission must be served: the floor, the shared map, the robot and its sensors."""


def _share(png: bytes, rgb: tuple[int, int, int]) -> float:
    image = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)[:, :, ::-1]
    return float(np.mean(np.all(image == np.array(rgb, np.uint8), axis=2)))


def _children(pid: int) -> list[int]:
    """The processes ``pid`` started (Linux /proc)."""
    found: list[int] = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        found += [int(child) for child in (task / "children").read_text().split()]
    return found


def test_the_recorder_daemon_serves_a_web_viewer_that_draws_the_running_mission(tmp_path):
    with Mesh("webview") as mesh:
        mesh.start_router().wait_line("agora router ", timeout_s=START_S)
        services = [mesh.start_agent("world", "--robots", "1"), mesh.start_agent("map-aggregator")]
        for daemon in services:
            daemon.wait_line(": running", timeout_s=START_S)
        robot = mesh.start_agent("robot", "--period", "0.02", actor_id="r1")
        robot.wait_line("agora agent robot r1: running", timeout_s=START_S)
        # Joining the mission once it runs, as an operator would.
        recorder = mesh.start_agent("recorder", "--web", "0", "--heartbeat", "2")
        url = recorder.wait_line("live viewer: ", timeout_s=START_S).split("live viewer: ", 1)[1].strip()
        recorder.wait_line("agora agent recorder recorder: running", timeout_s=START_S)
        assert url.startswith("http://127.0.0.1:") and "?url=rerun%2Bhttp://127.0.0.1:" in url, url
        stream = unquote(url.split("?url=", 1)[1])
        saved = tmp_path / "streamed.rrd"
        reader = subprocess.Popen([_rerun_cli(), "--port", str(free_loopback_port()), "--save", str(saved), stream],
                                  stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            with Chromium() as browser:
                browser.open(url)
                deadline, floor = time.monotonic() + DRAWN_S, 0.0
                while floor < DRAWN_SHARE and time.monotonic() < deadline:  # each screenshot takes a while
                    floor = _share(browser.screenshot(tmp_path / "viewer.png"), FLOOR_RGB)
                assert floor >= DRAWN_SHARE, (f"after {DRAWN_S} s the viewer draws no floor ({floor:.1%} of its "
                                              f"pixels); see {tmp_path / 'viewer.png'}\n{mesh.report()}")
            # A recorder killed outright takes its viewer's server with it: nothing is left serving, orphaned.
            servers = _children(recorder.pid)
            assert servers, "the recorder runs no viewer server"
            pidfds = [os.pidfd_open(pid) for pid in servers]
            try:
                recorder.kill()
                for pid, fd in zip(servers, pidfds, strict=True):  # a pidfd turns readable when its process ends
                    assert select.select([fd], [], [], 30.0)[0], f"viewer server {pid} outlived its killed recorder"
            finally:
                for fd in pidfds:
                    os.close(fd)
            assert reader.wait(timeout=60) is not None  # its stream ended with the server
        finally:
            if reader.poll() is None:
                reader.kill()
                reader.wait()
        paths = read_entity_paths(saved)
        missing = STREAMED - paths
        assert not missing, f"the viewer's stream lacks {sorted(missing)}"
        assert any(p.startswith("robots/r1/sensors/odometry") for p in paths), sorted(paths)
        for daemon in (robot, *services):
            daemon.interrupt()
            assert daemon.wait_exit(timeout_s=30.0) == 0, daemon.report()
