"""Bad input at the command line: every bad flag or mission/campaign value of ``agora run``, ``agora agent``
and ``agora sweep`` gets one line on stderr naming the key and what it expects, exit code 2, and no Zenoh
session is opened.

"No session" is observed, not assumed. Each case runs the command's ``main()`` in this process, with
``zenoh.open`` replaced by a probe that counts the call and refuses to open anything, the exit code
taken from ``SystemExit`` and stderr captured. A few cases also run as the real command, a subprocess
with a ``sitecustomize`` on PYTHONPATH that wraps ``zenoh.open`` to append a line to a log file; a
router started that way shows the probe sees the sessions a command does open.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from dataclasses import dataclass
from pathlib import Path

import pytest
import zenoh

from agora.deploy import cli

pytestmark = pytest.mark.timeout(60)

PROBE = """
import os
import zenoh

_open = zenoh.open


def _logged_open(*args, **kwargs):
    with open(os.environ["AGORA_SESSION_LOG"], "a") as log:
        log.write("zenoh.open\\n")
    return _open(*args, **kwargs)


zenoh.open = _logged_open
"""


@dataclass(frozen=True)
class Outcome:
    returncode: int
    stderr: str


class SessionOpened(RuntimeError):
    """What the in-process probe raises: a command under test must not get this far."""


@pytest.fixture
def agora(tmp_path, monkeypatch, capsys):
    """``agora(*args)``: ``agora.deploy.cli.main(args)`` in this process, in ``tmp_path``, with ``zenoh.open``
    counted and refused; returns (outcome, sessions opened)."""
    opened: list[object] = []

    def probe(*args: object, **kwargs: object) -> None:
        opened.append(args)
        raise SessionOpened("a Zenoh session was opened")

    monkeypatch.setattr(zenoh, "open", probe)
    monkeypatch.chdir(tmp_path)

    def run(*args: str) -> tuple[Outcome, int]:
        capsys.readouterr()
        try:
            code = cli.main(list(args))
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else 2
        except SessionOpened:
            code = -1
        return Outcome(returncode=int(code or 0), stderr=capsys.readouterr().err), len(opened)

    return run


@pytest.fixture
def agora_process(tmp_path):
    """``agora_process(*args)``: the real command with the zenoh.open probe; returns (process, sessions opened)."""
    probe_dir = tmp_path / "probe"
    probe_dir.mkdir()
    (probe_dir / "sitecustomize.py").write_text(PROBE)
    log = tmp_path / "sessions.log"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(probe_dir), os.environ.get("PYTHONPATH", "")]),
           "AGORA_SESSION_LOG": str(log)}

    def run(*args: str, popen: bool = False):
        argv = [sys.executable, "-m", "agora.deploy.cli", *args]
        if popen:
            return subprocess.Popen(argv, env=env, cwd=tmp_path, stderr=subprocess.PIPE, text=True)
        proc = subprocess.run(argv, env=env, cwd=tmp_path, capture_output=True, text=True, timeout=50)
        sessions = log.read_text().count("zenoh.open") if log.exists() else 0
        return proc, sessions

    run.sessions = lambda: log.read_text().count("zenoh.open") if log.exists() else 0
    return run


def test_the_probe_sees_a_session_being_opened(agora_process, tmp_path):
    router = agora_process("router", "--listen", "tcp/127.0.0.1:0", popen=True)
    try:
        line = router.stderr.readline()
        assert "running" in line, line
        assert agora_process.sessions() == 1
    finally:
        router.send_signal(signal.SIGINT)
        router.wait(timeout=30)
        router.stderr.close()


def test_the_in_process_probe_sees_a_session_being_opened(agora):
    outcome, sessions = agora("agent", "worker", "--connect", "tcp/127.0.0.1:9")
    assert sessions == 1, outcome.stderr  # good flags: the command went on to open its session


def _mission_file(tmp_path: Path, body: str) -> str:
    path = tmp_path / "mission.toml"
    path.write_text("[mission]\n" + textwrap.dedent(body))
    return str(path)


def _campaign_file(tmp_path: Path, body: str) -> str:
    path = tmp_path / "campaign.toml"
    path.write_text(textwrap.dedent(body))
    return str(path)


RUN_FLAGS = [  # (flags, what the one line must name)
    (["--config", "nofile.toml"], "--config nofile.toml"),
    (["--emax", "nan"], "--emax"),
    (["--emax", "inf"], "--emax"),
    (["--robots", "four"], "--robots"),
    (["--steps", "2.5"], "--steps"),
    (["--robots", "0"], "robots must be at least 1"),
    (["--steps", "-3"], "steps must be at least 1"),
    (["--workers", "-1"], "workers must be 0 or more"),
    (["--seed", "-1"], "seed must be 0 or more"),
    (["--floor", "nofloor.png"], "floor 'nofloor.png'"),
    (["--mode", "swarm"], "--mode"),
    (["--bogus"], "--bogus"),
]


@pytest.mark.parametrize("flags,names", RUN_FLAGS, ids=[" ".join(f) for f, _ in RUN_FLAGS])
def test_a_bad_run_flag_gets_one_line_and_exit_2_without_a_session(agora, tmp_path, flags, names):
    out = tmp_path / "out"
    proc, sessions = agora("run", *flags, "--out", str(out))
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and names in lines[0], proc.stderr
    assert sessions == 0 and not out.exists()


MISSION_VALUES = [  # ([mission] body, what the one line must name)
    ('robots = "four"', "robots must be an integer, got 'four'"),
    ("steps = 2.5", "steps must be an integer, got 2.5"),
    ("emax = nan", "emax must be a finite number, got nan"),
    ("emax = inf", "emax must be a finite number, got inf"),
    ("record = 1", "record must be true or false, got 1"),
    ('behaviours = "FOLLOW_PATH"', "behaviours must be a list of names"),
    ("robotz = 2", "unknown [mission] keys ['robotz']"),
    ("ks = 2.0", "ks must be a share from 0 to 1, got 2.0"),
    ("explorers = 99", "explorers must be 1 to 16, got 99"),
    ('start = "everywhere"', "start 'everywhere' is not one of"),
    ("robots = [", "not valid TOML"),
]


@pytest.mark.parametrize("body,names", MISSION_VALUES, ids=[b for b, _ in MISSION_VALUES])
def test_a_bad_mission_file_value_gets_one_line_and_exit_2_without_a_session(agora, tmp_path, body, names):
    out = tmp_path / "out"
    proc, sessions = agora("run", "--config", _mission_file(tmp_path, body), "--out", str(out))
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and names in lines[0], proc.stderr
    assert "mission.toml" in lines[0]  # the file the value came from
    assert sessions == 0 and not out.exists()


AGENT_FLAGS = [
    (["robot", "--emax", "nan"], "argument --emax: expected a finite number, got 'nan'"),
    (["world", "--robots", "four"], "argument --robots: expected an integer, got 'four'"),
    (["world", "--robots", "0"], "argument --robots: robots must be at least 1, got 0"),
    (["robot", "--period", "0"], "argument --period: expected a number greater than 0"),
    (["world", "--floor", "nofloor.png"], "argument --floor: floor 'nofloor.png'"),
    (["robot", "--exploration-mode", "swarm"], "argument --exploration-mode: unknown mode 'swarm'"),
    (["robot", "--planner", "fastest"], "argument --planner"),
    (["robot", "--mission", "nomission.toml"], "cannot read the mission file"),
    (["robot", "--driver", "serial:/dev/ttyUSB0"], "argument --driver: unknown driver 'serial'"),
    (["robot", "--sensor", "camera", "--obstacle-model", "none.msgpack"], "none.msgpack"),
    (["robot", "--mission", "a/*"], "argument --mission"),
    (["robot", "--connect", "notanendpoint"], "notanendpoint"),
    (["ghost"], "argument kind: invalid choice: 'ghost'"),
]


AGENT_MISSION_VALUES = [  # (kind, [mission] body, what the one line must name)
    ("robot", 'mode = "swarm"', "unknown mode 'swarm'"),
    ("map-aggregator", "emax = -1.0", "emax must be positive, got -1.0"),
    ("world", 'floor = "nofloor.png"', "floor 'nofloor.png'"),
    ("robot", 'mission = "a/b"', "mission must be letters, digits"),
    ("robot", "robotz = 1", "unknown [mission] keys ['robotz']"),
]


@pytest.mark.parametrize("kind,body,names", AGENT_MISSION_VALUES, ids=[b for _, b, _ in AGENT_MISSION_VALUES])
def test_a_bad_mission_file_value_stops_a_daemon_in_one_line_without_a_session(agora, tmp_path, kind, body, names):
    proc, sessions = agora("agent", kind, "--mission", _mission_file(tmp_path, body), "--connect", "tcp/127.0.0.1:9")
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and names in lines[0] and "mission.toml" in lines[0], proc.stderr
    assert sessions == 0


@pytest.mark.parametrize("flags,names", AGENT_FLAGS, ids=[" ".join(f) for f, _ in AGENT_FLAGS])
def test_a_bad_agent_flag_gets_one_line_and_exit_2_without_a_session(agora, flags, names):
    # An endpoint nothing listens on: were a session opened, the probe would log it all the same.
    connect = [] if "--connect" in flags or flags == ["ghost"] else ["--connect", "tcp/127.0.0.1:9"]
    proc, sessions = agora("agent", *flags, *connect)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and names in lines[0], proc.stderr
    assert sessions == 0


SWEEP = '[[sweep]]\nname = "x"\n'
CAMPAIGNS = [  # (campaign file, extra flags, what the one line must name)
    (None, [], "cannot read the campaign file"),
    (SWEEP + 'grid = { robots = ["four"] }\n', [], "sweep 'x': robots must be an integer, got 'four'"),
    (SWEEP + "grid = { robots = 4 }\n", [], "sweep 'x': grid robots must be a list of values, got 4"),
    ("[defaults]\nsteps = 2.5\n" + SWEEP + "grid = { robots = [1] }\n", [], "steps must be an integer, got 2.5"),
    (SWEEP + 'seeds = [0, "a"]\ngrid = { robots = [1] }\n', [], "seeds must be a list of integers"),
    (SWEEP + "base = { emax = nan }\ngrid = { robots = [1] }\n", [], "emax must be a finite number, got nan"),
    (SWEEP + "grid = { robotz = [1] }\n", [], "unknown mission field 'robotz'"),
    ("[campaign]\nprocesses = 0\n" + SWEEP + "grid = { robots = [1] }\n", [],
     "[campaign] processes must be an integer of at least 1, got 0"),
    (SWEEP + "grid = { robots = [1] }\n", ["--processes", "0"], "argument --processes"),
    (SWEEP + "grid = { robots = [1] }\n", ["--seeds", "two"], "argument --seeds"),
]


@pytest.mark.parametrize("text,flags,names", CAMPAIGNS, ids=[n for _, _, n in CAMPAIGNS])
def test_a_bad_campaign_gets_one_line_and_exit_2_without_a_session(agora, tmp_path, text, flags, names):
    path = str(tmp_path / "missing.toml") if text is None else _campaign_file(tmp_path, text)
    out = tmp_path / "out"
    proc, sessions = agora("sweep", path, "--out", str(out), *flags)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and names in lines[0], proc.stderr
    assert sessions == 0 and not out.exists()


@pytest.mark.parametrize("args", [
    ["run", "--emax", "nan"],
    ["agent", "world", "--robots", "0", "--connect", "tcp/127.0.0.1:9"],
    ["agent", "ghost"],
], ids=" ".join)
def test_the_real_command_refuses_bad_input_with_one_line_and_exit_2_without_a_session(agora_process, tmp_path,
                                                                                       args):
    """The same refusals as the in-process cases above, from the installed command in a process of its own."""
    proc, sessions = agora_process(*args, *(["--out", str(tmp_path / "out")] if args[0] == "run" else []))
    assert proc.returncode == 2, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert sessions == 0


HEAVY = ("zenoh", "rerun", "cv2", "scipy")
"""What a refused command line must not have loaded: each takes a good part of a second to import on a busy
machine, and the user waits for it before reading a one-line error."""
FAST_REFUSALS = [
    ["run", "--robots", "-1"],
    ["run", "--emax", "nan"],
    ["run", "--config", "nofile.toml"],
    ["agent", "robot", "--emax", "nan"],
    ["agent", "world", "--robots", "four"],
]


@pytest.mark.parametrize("argv", FAST_REFUSALS, ids=[" ".join(a) for a in FAST_REFUSALS])
def test_a_bad_flag_is_refused_before_zenoh_or_the_viewer_is_imported(tmp_path, argv):
    # Issue 26, point 9: parsing and checking come first, so the one-line error is quick (no wall-clock
    # assertion here: bench/cli_errors.py measures the time; this shows what the time is not spent on).
    script = textwrap.dedent(f"""
        import json, sys
        from agora.deploy.cli import main
        try:
            code = main({argv!r})
        except SystemExit as exc:  # argparse refuses a flag by exiting
            code = exc.code
        print(json.dumps(sorted({{m.split(".")[0] for m in sys.modules}} & set({HEAVY!r}))))
        sys.exit(code)
    """)
    proc = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, capture_output=True, text=True, timeout=50)
    assert proc.returncode == 2, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert proc.stdout.strip() == "[]", f"imported before refusing {argv}: {proc.stdout}"
