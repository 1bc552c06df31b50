"""`agora run --live`: the Rerun web viewer is served on localhost while the mission
runs, stays up afterwards, and Ctrl-C ends everything cleanly; so does Ctrl-C during a mission."""

from __future__ import annotations

import contextlib
import queue
import signal
import subprocess
import sys
import threading
import urllib.request
from collections.abc import Iterator

import pytest

pytestmark = [pytest.mark.slow, pytest.mark.timeout(90)]


def _lines(stream, out: queue.Queue) -> None:
    for line in iter(stream.readline, ""):
        out.put(line)
    out.put(None)


def _wait_for(lines: queue.Queue, text: str, *, timeout_s: float, seen: list[str]) -> str:
    while True:
        line = lines.get(timeout=timeout_s)
        if line is None:
            raise AssertionError(f"process ended before {text!r}:\n{''.join(seen)}")
        seen.append(line)
        if text in line:
            return line


@contextlib.contextmanager
def agora_run(*args: str) -> Iterator[tuple[subprocess.Popen, queue.Queue, list[str]]]:
    """`agora run ARGS` as a process, its stderr lines on a queue; killed at the end if still running."""
    proc = subprocess.Popen([sys.executable, "-m", "agora.deploy.cli", "run", *args],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    lines: queue.Queue = queue.Queue()
    threading.Thread(target=_lines, args=(proc.stderr, lines), daemon=True).start()
    try:
        yield proc, lines, []
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_live_viewer_is_served_and_ctrl_c_stops_it(tmp_path):
    with agora_run("--live", "--no-record", "--robots", "1", "--steps", "10", "--out", str(tmp_path)) as (
            proc, lines, seen):
        url = _wait_for(lines, "live viewer:", timeout_s=40, seen=seen).split("live viewer:", 1)[1].strip()
        assert url.startswith("http://127.0.0.1:")
        with urllib.request.urlopen(url, timeout=10) as response:
            assert response.status == 200
        _wait_for(lines, "stays up", timeout_s=60, seen=seen)
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=15) == 0, "".join(seen)


def test_ctrl_c_ends_a_running_mission_cleanly(tmp_path):
    with agora_run("--no-record", "--robots", "2", "--steps", "5000", "--out", str(tmp_path)) as (
            proc, lines, seen):
        _wait_for(lines, "tick   25/5000", timeout_s=60, seen=seen)
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=15) == 130, "".join(seen)
        while (line := lines.get(timeout=5)) is not None:
            seen.append(line)
        output = "".join(seen)
        assert "interrupted" in output and "Traceback" not in output, output
