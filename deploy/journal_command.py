"""``agora journal check|recover FILE``: what an aggregator journal holds, and saving what is intact.

``check`` lists the records (how many, the ticks they span, the robots they came
from) and every damaged stretch (byte offset, size, what is wrong); it exits 0
for a journal an aggregator would start from (a torn last record included: replay
drops it) and 1 for a damaged one. ``recover`` (or ``check --recover``) keeps
every intact record before and after the damage, writes them in place and keeps
the original as ``FILE.damaged-N``. The format is described in
``agora.agents.aggregator.journal``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from agora.deploy.cli_args import plain

if TYPE_CHECKING:
    from agora.agents.aggregator.journal import JournalScan

EXIT_DAMAGED = 1


def add_journal_parser(sub: argparse._SubParsersAction, formatter: type[argparse.HelpFormatter]) -> None:
    p = sub.add_parser("journal", help="check an aggregator journal for damage, or recover its intact records",
                       description=plain(__doc__), formatter_class=formatter)
    actions = p.add_subparsers(dest="journal_command", required=True)
    check = actions.add_parser("check", help="report the records and any damage (exit 1 when damaged)",
                               formatter_class=formatter)
    check.add_argument("file", type=Path, help="the journal (e.g. the aggregator's --journal file)")
    check.add_argument("--recover", action="store_true", help="then recover it, as 'agora journal recover' does")
    fix = actions.add_parser("recover", help="keep every intact record, move the original aside as FILE.damaged-N",
                             formatter_class=formatter)
    fix.add_argument("file", type=Path, help="the journal to recover in place")


def describe_records(result: JournalScan) -> str:
    entries = [entry for _, _, entry in result.records]
    if not entries:
        return "0 records"
    ticks = [e.tick for e in entries]
    robots = sorted({e.submission.rid for e in entries})
    return (f"{len(entries)} record{'s' if len(entries) != 1 else ''}, ticks {min(ticks)} to {max(ticks)}, "
            f"robots {', '.join(robots)}")


def _damage_lines(result: JournalScan) -> list[str]:
    lines = [f"damaged at byte {d.offset}: {d.kind} ({d.length} bytes up to "
             f"{'the next intact record' if d.offset + d.length < result.size else 'the end'})"
             for d in result.damage]
    if result.torn_tail is not None:
        lines.append(f"torn last record at byte {result.torn_tail} ({result.size - result.torn_tail} bytes): "
                     f"replay drops it")
    return lines


def check_command(path: Path) -> int:
    from agora.agents.aggregator.journal import scan

    result = scan(path.read_bytes())
    print(f"{path}: {describe_records(result)}; {result.size} bytes")
    for line in _damage_lines(result):
        print(line)
    if result.damage:
        print(f"{path} is damaged: an aggregator will not start from it; 'agora journal recover {path}' keeps "
              f"the {len(result.records)} intact records")
        return EXIT_DAMAGED
    print(f"{path}: no damage")
    return 0


def recover_command(path: Path) -> int:
    from agora.agents.aggregator.journal import NotAJournal, recover

    try:
        result, aside = recover(path)
    except NotAJournal as exc:
        print(f"agora journal recover: {exc}", file=sys.stderr)
        return EXIT_DAMAGED
    if aside is None:
        print(f"{path}: no damage, nothing to recover ({describe_records(result)})")
        return 0
    torn_bytes = result.size - result.torn_tail if result.torn_tail is not None else 0
    dropped = sum(d.length for d in result.damage) + torn_bytes
    print(f"{path}: kept {describe_records(result)}")
    print(f"dropped {dropped} bytes: " + "; ".join(_damage_lines(result)))
    print(f"the original is {aside}")
    return 0


def run_journal(args: argparse.Namespace) -> int:
    path: Path = args.file
    if not path.is_file():
        print(f"agora journal: {path}: no such file", file=sys.stderr)
        return 2
    if args.journal_command == "recover":
        return recover_command(path)
    status = check_command(path)
    if status and args.recover:
        return recover_command(path)
    return status
