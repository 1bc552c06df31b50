"""The recorder daemon's live web viewer, as a user sees it: ``agora agent recorder --web 0`` joins a running
mission and a real headless Chromium, opening the URL it prints, draws the floor and the shared map.

The check is on the pixels of a screenshot (saved beside the test's files): the viewer draws into a canvas,
so there is no DOM to read. The floor is logged in light grey (230) and the map's unmapped cells in dark grey
(64, agents/recording.py): a Rerun welcome page has neither over a large area.
"""

from __future__ import annotations

import time

import cv2
import numpy as np
import pytest

from agora.agents.recording import UNMAPPED_RGB
from tests.deploy.chromium import Chromium, chromium_binary
from tests.deploy.procs import Mesh

pytestmark = [pytest.mark.slow, pytest.mark.timeout(900),
              pytest.mark.skipif(chromium_binary() is None,
                                 reason="no Chromium on PATH (apt-get install chromium) to load the web viewer in")]
START_S = 90.0
DRAWN_S = 600.0
"""The viewer runs on the CPU (SwiftShader) on a shared machine: drawing can lag minutes behind the data."""
FLOOR_RGB = (230, 230, 230)
DRAWN_SHARE = 0.05
"""Of the screenshot's pixels: a map or floor drawn in the viewer's main view covers far more."""


def _share(png: bytes, rgb: tuple[int, int, int]) -> float:
    image = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)[:, :, ::-1]
    return float(np.mean(np.all(image == np.array(rgb, np.uint8), axis=2)))


def test_the_recorder_daemon_serves_a_web_viewer_that_draws_the_running_mission(tmp_path):
    with Mesh("webview") as mesh:
        mesh.start_router().wait_line("agora router ", timeout_s=START_S)
        services = [mesh.start_agent("world", "--robots", "1"), mesh.start_agent("map-aggregator")]
        for daemon in services:
            daemon.wait_line(": running", timeout_s=START_S)
        robot = mesh.start_agent("robot", "--period", "0.02", actor_id="r1")
        robot.wait_line("agora agent robot r1: running", timeout_s=START_S)
        # Joining the mission once it runs, as an operator would.
        recorder = mesh.start_agent("recorder", "--web", "0")
        url = recorder.wait_line("live viewer: ", timeout_s=START_S).split("live viewer: ", 1)[1].strip()
        recorder.wait_line("agora agent recorder recorder: running", timeout_s=START_S)
        assert url.startswith("http://127.0.0.1:") and "?url=rerun%2Bhttp://127.0.0.1:" in url, url
        with Chromium() as browser:
            browser.open(url)
            deadline = time.monotonic() + DRAWN_S
            floor = unmapped = 0.0
            while unmapped < DRAWN_SHARE and time.monotonic() < deadline:  # each screenshot takes a while
                png = browser.screenshot(tmp_path / "viewer.png")
                floor, unmapped = max(floor, _share(png, FLOOR_RGB)), _share(png, UNMAPPED_RGB)
            assert unmapped >= DRAWN_SHARE, (
                f"after {DRAWN_S} s the viewer shows no map ({unmapped:.1%} map, {floor:.1%} floor pixels); "
                f"see {tmp_path / 'viewer.png'}\n{mesh.report()}")
        for daemon in reversed(list(mesh.daemons.values())):
            daemon.interrupt()
            assert daemon.wait_exit(timeout_s=30.0) == 0, daemon.report()
