"""Ctrl-C or ``kill`` on a real ``agora sweep``: it stops at once, queued missions are not run, and it says
how to go on.

The sweep runs in its own process group, as a terminal's foreground job does. Once the
first missions have started (their folders appear) the test sends SIGINT to the whole
group, as Ctrl-C would, or SIGTERM to the sweep's own process only, as ``kill PID`` does;
then the sweep must pass the stop on to its workers itself.
"""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from tests.deploy.procs import REPO

pytestmark = [pytest.mark.slow, pytest.mark.timeout(90)]

CAMPAIGN = """
[campaign]
name = "long"
processes = 2

[defaults]
steps = 5000
emax = 1000.0
floor = "office"

[[sweep]]
name = "long missions"
seeds = [0, 1, 2, 3, 4, 5]
"""
STARTED_S = 45.0
EXIT_S = 15.0


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True


def _group_members(pgid: int) -> list[int]:
    """The processes of a process group now (Linux /proc)."""
    members = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue  # it ended while we looked
        if int(fields[2]) == pgid:
            members.append(int(stat.parent.name))
    return members


def _wait_gone(pids: list[int], timeout_s: float) -> list[int]:
    """Wait (on pidfds, no polling) until every one of ``pids`` has ended; those still alive at the deadline."""
    fds = {}
    for pid in pids:
        try:
            fds[os.pidfd_open(pid)] = pid
        except ProcessLookupError:
            pass  # gone already
    try:
        deadline = time.monotonic() + timeout_s
        pending = set(fds)
        while pending and (left := deadline - time.monotonic()) > 0:
            ready, _, _ = select.select(list(pending), [], [], left)  # a pidfd reads ready when its process ends
            pending -= set(ready)
        return [fds[fd] for fd in pending]
    finally:
        for fd in fds:
            os.close(fd)


def _sigint_as_in_a_terminal() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _ctrl_c(pid: int) -> None:
    os.killpg(pid, signal.SIGINT)


def _kill(pid: int) -> None:
    os.kill(pid, signal.SIGTERM)


@pytest.mark.parametrize("stop", [_ctrl_c, _kill], ids=["ctrl-c", "kill"])
def test_a_stopped_sweep_ends_at_once_without_running_its_queued_missions(tmp_path: Path, stop) -> None:
    campaign = tmp_path / "long.toml"
    campaign.write_text(textwrap.dedent(CAMPAIGN))
    out = tmp_path / "out"
    # As in a terminal's foreground job, SIGINT is not ignored (a job started in the background inherits it
    # ignored, and then only the workers' missions would hear Ctrl-C).
    proc = subprocess.Popen([sys.executable, "-m", "agora.deploy.cli", "sweep", str(campaign), "--out", str(out)],
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, preexec_fn=_sigint_as_in_a_terminal)
    try:
        # Polled, with deadlines: another process's folders and process group give nothing to wait on.
        deadline = time.monotonic() + STARTED_S
        while not (out / "missions").is_dir() or len(list((out / "missions").iterdir())) < 2:
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "no two missions started"
            time.sleep(0.2)

        workers = [pid for pid in _group_members(proc.pid) if pid != proc.pid]
        stop(proc.pid)

        try:
            code = proc.wait(EXIT_S)
        except subprocess.TimeoutExpired:
            pytest.fail(f"the sweep still runs {EXIT_S} s after being stopped")
        _, stderr = proc.communicate()
        assert code == 130, stderr
        assert "interrupted with 0 of 6 missions done" in stderr and "--resume" in stderr
        assert "Traceback" not in stderr
        assert len(list((out / "missions").iterdir())) == 2  # the four queued missions never started
        assert workers and not _wait_gone(workers, EXIT_S), "a worker outlived the sweep"  # they went with it
    finally:
        if _group_alive(proc.pid):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
