"""Real ``agora`` daemons as subprocesses, for multi-process tests on loopback.

Each daemon is ``python -m agora.deploy.cli ...`` with its stdout and stderr drained
by reader threads into line lists, so a test can wait for a line the process
prints ("agora agent KIND ID: running") instead of sleeping, and can show the
captured stderr when something goes wrong. :class:`Mesh` owns a router and the
daemons of one mission and kills whatever is still running when it exits, so a
failed test leaks no process.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from types import TracebackType
from typing import IO, Self

from agora.agents.runtime.ports import free_loopback_port

REPO = Path(__file__).resolve().parents[2]


def zenoh_thread(pid: int) -> int:
    """The id of one of Zenoh's runtime threads in process ``pid`` (Linux: named net-0, rx-0, ...).

    ``os.kill(tid, sig)`` sends a signal to the whole process but has the kernel hand it to that thread:
    what a Ctrl-C may do at any time when the process's main thread is busy.
    """
    tasks = Path(f"/proc/{pid}/task")
    for task in sorted(tasks.iterdir()):
        name = (task / "comm").read_text(encoding="utf-8").strip()
        if name.split("-")[0] in ("net", "rx", "tx", "app", "acc"):
            return int(task.name)
    raise AssertionError(f"no Zenoh runtime thread in process {pid}: "
                         f"{[(t / 'comm').read_text().strip() for t in tasks.iterdir()]}")


class DaemonExited(Exception):
    """The process ended before printing the line a test waited for."""


class Daemon:
    """One ``agora`` subprocess with its output captured line by line."""

    def __init__(self, name: str, argv: list[str], *,
                 on_exit: Callable[[Daemon], None] | None = None, wrapper: list[str] | None = None) -> None:
        """wrapper: what runs the command (``["ip", "netns", "exec", NS]`` puts it on another "host")."""
        self.name = name
        self._on_exit = on_exit
        self.command = list(argv)
        """The ``agora`` arguments this daemon was started with."""
        self.argv = [*(wrapper or []), sys.executable, "-m", "agora.deploy.cli", *argv]
        self._cond = threading.Condition()
        self._lines: dict[str, list[str]] = {"stdout": [], "stderr": []}
        self._eof: dict[str, bool] = {"stdout": False, "stderr": False}
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        # Own session: a Ctrl-C on pytest does not reach the daemons, the test decides who gets a signal.
        self.proc = subprocess.Popen(self.argv, cwd=REPO, env=env, stdin=subprocess.DEVNULL,
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                     bufsize=1, start_new_session=True)
        self._readers = [threading.Thread(target=self._drain, args=(stream, which), daemon=True,
                                          name=f"{name}-{which}")
                         for which, stream in (("stdout", self.proc.stdout), ("stderr", self.proc.stderr))]
        for reader in self._readers:
            reader.start()

    def _drain(self, stream: IO[str], which: str) -> None:
        for line in stream:
            with self._cond:
                self._lines[which].append(line.rstrip("\n"))
                self._cond.notify_all()
        with self._cond:
            self._eof[which] = True
            self._cond.notify_all()
        if which == "stderr" and self._on_exit is not None:
            self._on_exit(self)  # stderr closes when the process ends (or closes it itself)

    @property
    def pid(self) -> int:
        return self.proc.pid

    @property
    def returncode(self) -> int | None:
        return self.proc.poll()

    def lines(self, which: str = "stderr") -> list[str]:
        with self._cond:
            return list(self._lines[which])

    def wait_line(self, needle: str, *, timeout_s: float, which: str = "stderr",
                  when: Callable[[str], bool] | None = None) -> str:
        """Block until a line containing ``needle`` (and for which ``when`` holds) is printed; the line.

        Raises :class:`DaemonExited` if the stream ends first and TimeoutError after ``timeout_s``.
        """
        deadline = time.monotonic() + timeout_s
        with self._cond:
            seen = 0
            while True:
                for line in self._lines[which][seen:]:
                    if needle in line and (when is None or when(line)):
                        return line
                seen = len(self._lines[which])
                if self._eof[which]:
                    raise DaemonExited(f"{self.name} closed its {which} before printing {needle!r}\n"
                                       f"{self.report()}")
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise TimeoutError(f"{self.name} printed no {needle!r} within {timeout_s} s\n{self.report()}")
                self._cond.wait(remaining)

    def interrupt(self) -> None:
        """SIGINT, as Ctrl-C would send it."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)

    def kill(self) -> None:
        """SIGKILL (no clean-up in the process) and reap it."""
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait()

    def wait_exit(self, *, timeout_s: float) -> int | None:
        """The exit code, or None if the process is still running after ``timeout_s``."""
        try:
            return self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            return None

    def close(self) -> None:
        """Kill if still running, then let the readers reach end of file."""
        self.kill()
        for reader in self._readers:
            reader.join(timeout=5.0)

    def report(self, *, tail: int = 80) -> str:
        """Who this is, how it ended and the last lines of its stderr (for assertion messages)."""
        with self._cond:
            ended = self._eof["stderr"]
        if ended:  # stderr closes a moment before the process is reaped: show its exit code
            self.wait_exit(timeout_s=1.0)
        with self._cond:
            err = self._lines["stderr"][-tail:]
            out = self._lines["stdout"][-tail:]
        text = [f"--- {self.name} (pid {self.proc.pid}, exit code {self.proc.poll()}): {' '.join(self.argv)}",
                "--- stderr:", *err]
        if out:
            text += ["--- stdout:", *out]
        return "\n".join(text)


class Mesh:
    """A router on a free loopback port plus client daemons of one mission.

    Use as a context manager: on exit every daemon still running is killed.
    ``on_exit(daemon)`` is called on a reader thread when a daemon's stderr closes.
    With ``config_dir`` (a folder ``agora secure init`` wrote for ``port``), the router and
    every daemon start from their own file there (``router.json5``, ``{actor id}.json5``)
    instead of plain TCP flags.
    """

    def __init__(self, mission: str, *, on_exit: Callable[[Daemon], None] | None = None,
                 config_dir: Path | None = None, port: int | None = None) -> None:
        self.mission = mission
        self.on_exit = on_exit
        self.port = port or free_loopback_port()
        self.config_dir = config_dir
        self.endpoint = f"{'tls' if config_dir else 'tcp'}/127.0.0.1:{self.port}"
        self.daemons: dict[str, Daemon] = {}
        self.restarted: list[Daemon] = []
        """Earlier processes of restarted daemons, for reports."""

    def __enter__(self) -> Self:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def close(self) -> None:
        for daemon in reversed(list(self.daemons.values())):
            daemon.close()

    def start_router(self) -> Daemon:
        if self.config_dir is not None:
            return self._start("router", ["router", "--config", str(self.config_dir / "router.json5")])
        return self._start("router", ["router", "--listen", self.endpoint])

    def start_agent(self, kind: str, *extra: str, actor_id: str | None = None, name: str | None = None) -> Daemon:
        """name: the daemon's name in this mesh (default the actor id, else the kind); an actor started
        again beside its old daemon needs a new one (or use :meth:`restart`)."""
        if self.config_dir is not None:
            zenoh_args = ["--config", str(self.config_dir / f"{actor_id or kind}.json5")]
        else:
            zenoh_args = ["--connect", self.endpoint, "--mode", "client"]
        argv = ["agent", kind, "--mission", self.mission, *zenoh_args]
        if actor_id is not None:
            argv += ["--id", actor_id]
        return self._start(name or actor_id or kind, argv + list(extra))

    def restart(self, name: str) -> Daemon:
        """Start ``name`` again with the same command line, once its process has ended."""
        old = self.daemons[name]
        if old.returncode is None:
            raise ValueError(f"{name} is still running (pid {old.pid})")
        old.close()
        self.restarted.append(old)
        del self.daemons[name]
        return self._start(name, old.command)

    def _start(self, name: str, argv: list[str]) -> Daemon:
        if name in self.daemons:
            raise ValueError(f"a daemon named {name!r} is already running in this mesh")
        daemon = Daemon(name, argv, on_exit=self.on_exit)
        self.daemons[name] = daemon
        return daemon

    def report(self) -> str:
        return "\n".join(d.report() for d in [*self.restarted, *self.daemons.values()])
