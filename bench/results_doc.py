"""Write a bench's table into docs/results/performance.md: commit, date and command at the top of its section.

Each bench owns one section (between ``<!-- name -->`` markers), so the benches can be re-run one at a time.
"""

from __future__ import annotations

import contextlib
import datetime
import inspect
import re
import shlex
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

DOC = Path(__file__).resolve().parent.parent / "docs" / "results" / "performance.md"
TITLE = "# Performance (issue 28)\n\nWritten by the bench scripts; each section says how it was made.\n"


def _commit() -> str:
    root = DOC.parent.parent.parent
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True,
                                text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                               capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    ours = str(DOC.relative_to(root))  # the results file itself: the other bench may just have written it
    changed = sorted({line[3:] for line in dirty.splitlines() if line[3:] and line[3:] != ours})
    return commit + (f" (with uncommitted changes to {', '.join(changed)})" if changed else "")


def write_section(name: str, title: str, body: str) -> None:
    """Replace (or append) section ``name`` of the results file with ``body`` under a header."""
    root = DOC.parent.parent.parent
    script = Path(sys.argv[0]).resolve()
    shown = str(script.relative_to(root)) if script.is_relative_to(root) else sys.argv[0]
    command = " ".join(shlex.quote(a) for a in [".venv/bin/python", shown, *sys.argv[1:]])
    stamp = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    section = (f"<!-- {name} -->\n## {title}\n\n- commit: {_commit()}\n- date: {stamp}\n- command: `{command}`\n\n"
               f"```\n{body.rstrip()}\n```\n<!-- /{name} -->\n")
    DOC.parent.mkdir(parents=True, exist_ok=True)
    text = DOC.read_text() if DOC.exists() else TITLE
    pattern = re.compile(rf"<!-- {re.escape(name)} -->.*?<!-- /{re.escape(name)} -->\n", re.S)
    text = pattern.sub(lambda _: section, text) if pattern.search(text) else text.rstrip() + "\n\n" + section
    DOC.write_text(text)


@contextlib.contextmanager
def patient_lockstep(done_timeout_s: float = 900.0) -> Iterator[None]:
    """Missions whose conductor waits up to ``done_timeout_s`` for a robot's tick (default 5 s).

    On a loaded machine a tick of the old evaluation path can take longer than 5 s, and the conductor then
    goes on without the robots, which ends the mission early and makes old and new incomparable.
    """
    import agora.deploy.mission as mission

    original = mission.Conductor

    # The conductor's keyword for it: done_timeout_s before the back-pressure merge, patience_s since.
    accepted = inspect.signature(original.__init__).parameters
    keyword = next((k for k in ("done_timeout_s", "patience_s") if k in accepted), None)

    def conductor(*args, **kwargs):  # noqa: ANN002, ANN003, ANN202
        if keyword is not None:
            kwargs.setdefault(keyword, done_timeout_s)
        return original(*args, **kwargs)

    mission.Conductor = conductor
    try:
        yield
    finally:
        mission.Conductor = original


async def warm_up(out: Path) -> None:
    """One short mission first, unmeasured: the first mission of a process pays one-off costs (imports,
    generated code, caches) that would otherwise be charged to whichever row runs first."""
    from agora.deploy.mission import MissionConfig, run_mission

    with patient_lockstep():
        await run_mission(MissionConfig(robots=2, steps=3, record=False, out=out))
