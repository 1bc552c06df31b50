"""Help texts: plain text (no reStructuredText markup) and each option's default, taken from where the
default is defined (MissionConfig for ``agora run``)."""

from __future__ import annotations

import argparse
import dataclasses
import re
import subprocess
import sys

import pytest

from agora.deploy import calibrate, calibrate_loop, sweep, vision
from agora.deploy.cli import build_parser
from agora.deploy.mission_config import MissionConfig

pytestmark = pytest.mark.timeout(60)
MARKUP = re.compile(r"``|:(class|func|data|meth|mod):`")


def _agora_help(*args: str) -> str:
    proc = subprocess.run([sys.executable, "-m", "agora.deploy.cli", *args, "--help"], capture_output=True,
                          text=True, timeout=50)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


def _option_help(text: str, flag: str) -> str:
    """The help of one option in argparse's output: its line and the indented lines that follow."""
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if line.lstrip().startswith(flag + " ") or line.strip() == flag
                 or line.lstrip().startswith(flag + ","))
    block = [lines[start]]
    for line in lines[start + 1:]:
        if re.match(r"\s{2}\S", line) and not re.match(r"\s{20,}", line) or not line.strip():
            break
        block.append(line)
    return " ".join(" ".join(block).split())


@pytest.mark.parametrize("command", [[], ["run"], ["agent"], ["router"], ["journal"], ["journal", "check"],
                                     ["sweep"], ["calibrate"], ["calibrate-loop"], ["vision"], ["vision", "train"]])
def test_help_is_plain_text(command):
    text = _agora_help(*command)
    assert not MARKUP.search(text), text
    assert text.startswith("usage: agora")


FLAGS = {"--robots": "robots", "--mode": "mode", "--floor": "floor", "--seed": "seed", "--steps": "steps",
         "--workers": "workers", "--emax": "emax", "--out": "out", "--sensor": "sensor", "--routes": "routes",
         "--explorers": "explorers", "--vision-training-frames": "vision_training_frames"}


def test_run_help_shows_the_defaults_mission_config_defines():
    text = _agora_help("run")
    defaults = {f.name: f.default for f in dataclasses.fields(MissionConfig)}
    for flag, name in FLAGS.items():
        assert f"(default: {defaults[name]})" in _option_help(text, flag), (flag, _option_help(text, flag))


def _parsers() -> list[argparse.ArgumentParser]:
    """Every parser of the command line, subcommands' included."""
    found, todo = [], [build_parser(), sweep_parser(), calibrate_parser(), calibrate_loop_parser(),
                       vision.build_parser()]
    while todo:
        parser = todo.pop()
        found.append(parser)
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                todo.extend(action.choices.values())
    return found


def _captured_parser(main) -> argparse.ArgumentParser:  # noqa: ANN001
    """The parser a command's main() builds, caught as it parses --help."""
    caught: list[argparse.ArgumentParser] = []
    original = argparse.ArgumentParser.parse_args

    def grab(self, *args, **kwargs):  # noqa: ANN001, ANN002, ANN003
        caught.append(self)
        raise SystemExit(0)

    argparse.ArgumentParser.parse_args = grab
    try:
        with pytest.raises(SystemExit):
            main(["--help"])
    finally:
        argparse.ArgumentParser.parse_args = original
    return caught[0]


def sweep_parser() -> argparse.ArgumentParser:
    return _captured_parser(sweep.main)


def calibrate_parser() -> argparse.ArgumentParser:
    return _captured_parser(calibrate.main)


def calibrate_loop_parser() -> argparse.ArgumentParser:
    return _captured_parser(calibrate_loop.main)


SWITCHES = (argparse._StoreTrueAction, argparse._StoreFalseAction, argparse._CountAction, argparse._HelpAction)


def test_every_option_with_a_default_shows_it():
    checked = 0
    for parser in _parsers():
        text = parser.format_help()
        for action in parser._actions:
            if not action.option_strings or isinstance(action, SWITCHES) or action.default in (None, argparse.SUPPRESS):
                continue
            shown = _option_help(text, action.option_strings[0])
            assert "(default:" in shown, (parser.prog, action.option_strings, shown)
            checked += 1
    assert checked >= 30  # agent, calibrate, calibrate-loop, vision and the Zenoh flags' defaults
