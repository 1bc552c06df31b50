"""How soon the recorder daemon's web viewer has the mission's data (issue 27, point 7: within 5 s).

Real processes on loopback: a router, the world, the Map Aggregator and one robot daemon run a mission;
then, per trial, ``agora agent recorder --web 0`` joins it and a Rerun client (``rerun --save``) reads the
viewer's data stream as a browser would. The script times, from the recorder's start: its printed viewer
address, and the first floor, robot pose, footprint scan and shared map in the stream. It also reports the
recorder's CPU time. A browser draws what the stream carries; how fast it draws depends on its GPU (see
tests/deploy/test_recorder_web.py for a real Chromium).

    .venv/bin/python bench/viewer_data.py [--trials 3]
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
import warnings
from pathlib import Path
from urllib.parse import unquote

from agora.agents.recording import _rerun_cli, read_entity_paths
from agora.agents.runtime.ports import free_loopback_port

WANTED = {"floor": "world/truth_floor", "pose": "robots/r1/pose/estimated", "scan": "robots/r1/sensors/footprint",
          "map": "world/map"}
DEADLINE_S = 120.0
warnings.filterwarnings("ignore", message="RRD file has no footer")  # the file is still being written
TICKS_S = os.sysconf("SC_CLK_TCK")


class Proc:
    """An ``agora`` process with its stderr lines collected."""

    def __init__(self, *argv: str) -> None:
        self.proc = subprocess.Popen([sys.executable, "-m", "agora.deploy.cli", *argv], stdin=subprocess.DEVNULL,
                                     stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                                     start_new_session=True)
        self.lines: list[str] = []
        self._cond = threading.Condition()
        threading.Thread(target=self._drain, daemon=True).start()

    def _drain(self) -> None:
        assert self.proc.stderr is not None
        for line in self.proc.stderr:
            with self._cond:
                self.lines.append(line.rstrip("\n"))
                self._cond.notify_all()

    def wait_line(self, needle: str, timeout_s: float = DEADLINE_S) -> str:
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                for line in self.lines:
                    if needle in line:
                        return line
                if not self._cond.wait(deadline - time.monotonic()) and time.monotonic() > deadline:
                    raise TimeoutError(f"no {needle!r}: {self.lines[-5:]}")

    def cpu_s(self) -> float:
        fields = Path(f"/proc/{self.proc.pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / TICKS_S

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


def trial(endpoint: str, folder: Path, n: int) -> dict[str, float]:
    started = time.perf_counter()
    recorder = Proc("agent", "recorder", "--mission", "viewer", "--mode", "client", "--connect", endpoint,
                    "--web", "0", "--heartbeat", "0")
    seen: dict[str, float] = {}
    reader = None
    try:
        url = recorder.wait_line("live viewer: ").split("live viewer: ", 1)[1]
        seen["url"] = time.perf_counter() - started
        saved = folder / f"trial{n}.rrd"
        reader = subprocess.Popen([_rerun_cli(), "--port", str(free_loopback_port()), "--save", str(saved),
                                   unquote(url.split("?url=", 1)[1])], stdin=subprocess.DEVNULL,
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        while len(seen) <= len(WANTED) and time.perf_counter() - started < DEADLINE_S:
            try:
                paths = read_entity_paths(saved) if saved.exists() else set()
            except Exception:  # noqa: BLE001 - a file being written: read again
                paths = set()
            now = time.perf_counter() - started
            for name, entity in WANTED.items():
                if entity in paths:
                    seen.setdefault(name, now)
            time.sleep(0.05)  # polling a file another process writes; nothing to wait on
        seen["cpu"] = recorder.cpu_s()
    finally:
        recorder.stop()
        if reader is not None:
            reader.terminate()
            reader.wait()
    return seen


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=3)
    args = parser.parse_args()
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    mesh = [Proc("router", "--listen", endpoint)]
    try:
        mesh[0].wait_line(": running")
        common = ("--mission", "viewer", "--mode", "client", "--connect", endpoint)
        mesh += [Proc("agent", "world", "--robots", "1", *common), Proc("agent", "map-aggregator", *common)]
        for p in mesh[1:]:
            p.wait_line(": running")
        mesh.append(Proc("agent", "robot", "--id", "r1", "--period", "0.02", *common))
        mesh[-1].wait_line(": running")
        with tempfile.TemporaryDirectory() as folder:
            rows = [trial(endpoint, Path(folder), n) for n in range(args.trials)]
    finally:
        for p in reversed(mesh):
            p.stop()
    columns = ["url", *WANTED, "cpu"]
    print("seconds from `agora agent recorder --web 0` starting until the viewer's stream has ...")
    print("trial  " + "  ".join(f"{c:>7}" for c in ["address", *WANTED, "rec CPU"]))
    for n, row in enumerate(rows):
        print(f"{n:5d}  " + "  ".join(f"{row[c]:7.2f}" if c in row else "      -" for c in columns))
    print(f"load average: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")


if __name__ == "__main__":
    main()
