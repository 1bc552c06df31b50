"""A headless Chromium driven over the DevTools protocol on a pipe (``--remote-debugging-pipe``), for tests
that look at a web page as a user would: load it, let it run, take a screenshot.

No browser-automation package: Chromium reads NUL-terminated JSON commands on its fd 3 and writes its
replies and events on fd 4. ``chromium_binary()`` is None where no Chromium is installed (tests skip).
"""

from __future__ import annotations

import base64
import json
import os
import shutil
import subprocess
import tempfile
import threading
from pathlib import Path
from types import TracebackType
from typing import Any, Self

NAMES = ("chromium", "chromium-browser", "google-chrome", "chrome")


def chromium_binary() -> str | None:
    return next((found for name in NAMES if (found := shutil.which(name))), None)


class Chromium:
    """One headless browser with one page; use as a context manager (the process is killed at the end)."""

    def __init__(self, *, width: int = 1280, height: int = 800) -> None:
        binary = chromium_binary()
        if binary is None:
            raise FileNotFoundError(f"no Chromium ({', '.join(NAMES)}) on PATH")
        self._profile = tempfile.TemporaryDirectory(prefix="agora-chromium-")
        commands_r, self._commands = os.pipe()
        self._replies, replies_w = os.pipe()

        def fds() -> None:  # in the child: the protocol's fds 3 (commands in) and 4 (replies out)
            os.dup2(commands_r, 100)  # first out of the way of 3 and 4, which a pipe's ends may be
            os.dup2(replies_w, 101)
            os.dup2(100, 3)  # dup2 makes the copy inheritable
            os.dup2(101, 4)

        # WebGL on the CPU (SwiftShader): no GPU in a test machine; no sandbox as root.
        self.proc = subprocess.Popen(
            [binary, "--headless", "--remote-debugging-pipe", "--no-sandbox", "--no-first-run",
             "--use-gl=angle", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
             f"--window-size={width},{height}", f"--user-data-dir={self._profile.name}", "--no-startup-window"],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            preexec_fn=fds, close_fds=False)
        os.close(commands_r)
        os.close(replies_w)
        self._next_id = 0
        self._buffer = b""
        self._lock = threading.Lock()
        self.session = ""

    def __enter__(self) -> Self:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait()
        for fd in (self._commands, self._replies):
            try:
                os.close(fd)
            except OSError:
                pass
        self._profile.cleanup()

    def _read_message(self) -> dict[str, Any]:
        while b"\0" not in self._buffer:
            chunk = os.read(self._replies, 1 << 16)
            if not chunk:
                raise ConnectionError(f"Chromium closed its DevTools pipe (exit code {self.proc.poll()})")
            self._buffer += chunk
        message, self._buffer = self._buffer.split(b"\0", 1)
        return json.loads(message)

    def call(self, method: str, params: dict[str, Any] | None = None, *, page: bool = True) -> dict[str, Any]:
        """Send one command (to the page's session unless ``page`` is False) and return its result."""
        with self._lock:
            self._next_id += 1
            command: dict[str, Any] = {"id": self._next_id, "method": method, "params": params or {}}
            if page and self.session:
                command["sessionId"] = self.session
            os.write(self._commands, json.dumps(command).encode() + b"\0")
            while True:
                reply = self._read_message()
                if reply.get("id") == command["id"]:
                    if "error" in reply:
                        raise RuntimeError(f"{method}: {reply['error']}")
                    return reply.get("result", {})

    def open(self, url: str) -> None:
        """Open ``url`` in a new page and attach to it."""
        target = self.call("Target.createTarget", {"url": url}, page=False)["targetId"]
        self.session = self.call("Target.attachToTarget", {"targetId": target, "flatten": True},
                                 page=False)["sessionId"]

    def screenshot(self, path: Path | None = None) -> bytes:
        """The page as a PNG (also written to ``path``)."""
        png = base64.b64decode(self.call("Page.captureScreenshot", {"format": "png"})["data"])
        if path is not None:
            Path(path).write_bytes(png)
        return png
