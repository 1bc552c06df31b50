"""What every ``agora`` command's parser shares: one-line errors, typed flags, help that shows defaults.

A bad flag is reported as one line, ``agora run: argument --robots: expected an
integer, got 'four'``, with exit code 2 (argparse's usage block is left to
``--help``). Help shows each option's default: taken from the option itself, or,
for the mission's settings (unset on the command line so that a mission file can set
them), from :class:`~agora.deploy.mission_config.MissionConfig` via :func:`mission_default`
and from :mod:`agora.schemas.defaults` via :func:`shared_default`. Those two are
looked up only when help is printed: building a parser imports no schema.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import re
import sys
import textwrap
from collections.abc import Callable
from typing import Any, NoReturn

EXIT_USAGE = 2
_NAME = re.compile(r"[A-Za-z0-9_.-]+")


class DefaultsHelpFormatter(argparse.HelpFormatter):
    """Plain help text with ``(default: X)`` after every option that has a value by default.

    Unset options (None) and on/off switches show nothing: their help says what they do. Descriptions are
    wrapped paragraph by paragraph, and a "- " list keeps one item a line."""

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        out = []
        for paragraph in textwrap.dedent(text).strip("\n").split("\n\n"):
            blocks: list[tuple[str, list[str]]] = []  # ("verbatim" | "item" | "text", lines)
            for line in paragraph.splitlines():
                kind = "verbatim" if line.startswith(" ") else "item" if line.startswith("- ") else "text"
                if blocks and (kind == blocks[-1][0] != "item" or (kind == "text" and blocks[-1][0] == "item")):
                    blocks[-1][1].append(line)
                else:
                    blocks.append((kind, [line]))
            for kind, lines in blocks:
                if kind == "verbatim":
                    out.append("\n".join(indent + line for line in lines))
                else:
                    out.append(textwrap.fill(" ".join(line.strip() for line in lines), width, initial_indent=indent,
                                             subsequent_indent=indent + ("  " if kind == "item" else "")))
            out.append("")
        return "\n".join(out).rstrip("\n").replace("\n\n\n", "\n\n")

    def _get_help_string(self, action: argparse.Action) -> str:
        text = _LAZY_DEFAULT.sub(_lazy_default, action.help or "")
        if "(default" in text or not action.option_strings or action.default in (None, argparse.SUPPRESS):
            return text
        if isinstance(action, (argparse._StoreTrueAction, argparse._StoreFalseAction, argparse._CountAction,
                               argparse._HelpAction)):
            return text
        return f"{text} (default: %(default)s)"


class OneLineParser(argparse.ArgumentParser):
    """An ArgumentParser that reports a usage error in one line on stderr and exits 2; its help shows defaults.

    Subcommands' parsers are of the same class (argparse makes them so), hence the same formatter."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", DefaultsHelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> NoReturn:
        print(f"{self.prog}: {message} (see '{self.prog} --help')", file=sys.stderr)
        sys.exit(EXIT_USAGE)


def plain(doc: str) -> str:
    """A docstring as plain help text: ``code`` markup unwrapped, :role:`x` references reduced to x."""
    text = re.sub(r":[a-z]+:`~?([^`]*)`", r"\1", doc)
    return re.sub(r"``([^`]*)``", r"\1", text).strip()


_LAZY_DEFAULT = re.compile(r"\{(mission|shared)\.(\w+)\}")


def mission_default(name: str) -> str:
    """``(default: X)`` for MissionConfig field ``name`` (read when help is printed)."""
    return f"(default: {{mission.{name}}})"


def shared_default(name: str) -> str:
    """``(default: X)`` for the constant ``name`` of :mod:`agora.schemas.defaults` (read when help is printed).

    A help text may also name such a constant itself, ``{shared.MODES}``, or a MissionConfig default,
    ``{mission.robots}``: the formatter writes the value in (a tuple as a list of names)."""
    return f"(default: {{shared.{name}}})"


def _lazy_default(match: re.Match[str]) -> str:
    where, name = match.groups()
    if where == "shared":
        from agora.schemas import defaults

        value = getattr(defaults, name)
    else:
        from agora.deploy.mission_config import MissionConfig

        field = next(f for f in dataclasses.fields(MissionConfig) if f.name == name)
        if field.default is not dataclasses.MISSING:
            value = field.default
        else:
            assert field.default_factory is not dataclasses.MISSING
            value = field.default_factory()
    if isinstance(value, tuple):
        return ", ".join(map(str, value)).replace("%", "%%")
    return ("none" if value is None else str(value)).replace("%", "%%")


def integer(*, lo: int | None = None) -> Callable[[str], int]:
    """An argparse type: an integer, at least ``lo``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if lo is not None and value < lo:
            raise argparse.ArgumentTypeError(f"expected an integer of at least {lo}, got {value}")
        return value

    parse.__name__ = "integer"
    return parse


def number(*, above: float | None = None) -> Callable[[str], float]:
    """An argparse type: a finite number, greater than ``above``."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
        if above is not None and value <= above:
            raise argparse.ArgumentTypeError(f"expected a number greater than {above:g}, got {value:g}")
        return value

    parse.__name__ = "number"
    return parse


def name(text: str) -> str:
    """An argparse type: a name that can be one chunk of a Zenoh key (letters, digits, '_', '.', '-')."""
    if not _NAME.fullmatch(text):
        raise argparse.ArgumentTypeError(f"expected letters, digits, '_', '.' or '-', got {text!r}")
    return text


def parser(**kwargs: Any) -> OneLineParser:
    """A top-level parser for an agora command: one-line errors, defaults in the help."""
    return OneLineParser(**kwargs)
