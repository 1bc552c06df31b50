"""The journal never eats data: damage in the middle of an aggregator's journal stops the aggregator
from starting (naming the file and the byte) and leaves the file as it was; ``agora journal check``
reports it; ``agora journal recover`` keeps every intact record before and after it, and an aggregator
restarted on the recovered file rebuilds the map from them. Only a torn last record is dropped."""

from __future__ import annotations

import asyncio
import struct
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from agora.agents.aggregator.actor import MapAggregator
from agora.agents.aggregator.journal import Journal, JournalDamaged, JournalEntry, encode_record, scan
from agora.agents.aggregator.store import MapStore
from agora.agents.runtime import keys
from agora.deploy.cli import main
from agora.robot_core import rle
from agora.robot_core.cells import UNMAPPED, encode_cells
from agora.robot_core.local_map import MapGeometry
from agora.schemas.common import Ack, PoseData
from agora.schemas.compute import Economy
from agora.schemas.mapping import LocalMapSubmission, MapSummary, ScanRecord, SubmissionReceipt

pytestmark = pytest.mark.timeout(60)
GEOMETRY = MapGeometry(env_cells=504)
RECORDS = 59
DAMAGED = 10


def _submission(i: int) -> LocalMapSubmission:
    """Record i: robot r1..r3, each of its own local map, a band of free cells that grows with i."""
    grid = np.full((84, 84), UNMAPPED, dtype=np.uint8)
    grid[5:10 + i % 60, 10:70] = encode_cells(False, 2.0 + i % 7, error_scale=40.0)
    rid = f"r{1 + i % 3}"
    return LocalMapSubmission(rid=rid, seq=i // 3, index=(i % 8, i // 8), cells_rle=rle.compress(grid),
                              scans=[ScanRecord(scan_id=i, pose=PoseData(x_m=1, y_m=1, theta_rad=0),
                                                error_cells2=2.0)])


SUBMISSIONS = [_submission(i) for i in range(RECORDS)]


def _write_journal(path: Path) -> list[int]:
    """A journal of RECORDS decided submissions; returns each record's offset."""
    journal = Journal(path, fresh=True)
    for i, sub in enumerate(SUBMISSIONS):
        journal.append(JournalEntry(tick=i, submission=sub))
    journal.close()
    return [start for start, _, _ in scan(path.read_bytes()).records]


def _damage(path: Path, how: str) -> int:
    """Damage record DAMAGED in place; returns its offset."""
    offsets = _write_journal(path)
    start, end = offsets[DAMAGED], offsets[DAMAGED + 1]
    data = bytearray(path.read_bytes())
    if how == "8 bytes overwritten":
        middle = (start + end) // 2
        data[middle:middle + 8] = b"\xde\xad\xbe\xef" * 2
    else:  # the length header set to 2**31
        data[start + 4:start + 8] = struct.pack(">I", 2**31)
    path.write_bytes(bytes(data))
    return start


def _map_of(submissions: list[LocalMapSubmission]) -> MapStore:
    store = MapStore(GEOMETRY, Economy(emax=40.0))
    for tick, sub in submissions:
        store.submit(sub, tick=tick)
    return store


def _agora_process(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "agora.deploy.cli", *args], capture_output=True, text=True,
                          timeout=60)


@pytest.fixture
def agora(capsys) -> Callable[..., subprocess.CompletedProcess[str]]:
    """``agora(*args)``: the CLI's main() in this process, its exit code, stdout and stderr (as a subprocess gives)."""

    def run(*args: str) -> subprocess.CompletedProcess[str]:
        capsys.readouterr()
        try:
            code = main(list(args))
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else 2
        out = capsys.readouterr()
        return subprocess.CompletedProcess(list(args), int(code or 0), out.out, out.err)

    return run


HOW = ["8 bytes overwritten", "length header 2**31"]


@pytest.mark.parametrize("how", HOW)
def test_replay_refuses_a_damaged_middle_record_and_leaves_the_file_untouched(tmp_path, how):
    path = tmp_path / "aggregator.journal"
    offset = _damage(path, how)
    before = path.read_bytes()
    with pytest.raises(JournalDamaged) as caught:
        list(Journal(path).replay())
    assert caught.value.damage.offset == offset
    message = str(caught.value)
    assert "\n" not in message and str(path) in message and f"byte {offset}" in message
    assert path.read_bytes() == before  # nothing cut off, nothing appended


@pytest.mark.parametrize(("how", "in_process"), [(HOW[0], False), (HOW[1], True)],
                         ids=["a process: " + HOW[0], "in process: " + HOW[1]])
def test_the_daemon_refuses_to_start_with_one_line_naming_file_and_offset(tmp_path, how, in_process, agora):
    path = tmp_path / "aggregator.journal"
    offset = _damage(path, how)
    before = path.read_bytes()
    # No router listens on this endpoint: the journal is checked before a session is opened.
    run = agora if in_process else _agora_process
    proc = run("agent", "map-aggregator", "--journal", str(path), "--connect", "tcp/127.0.0.1:9")
    assert proc.returncode == 1
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert str(path) in lines[0] and f"damaged at byte {offset}" in lines[0]
    assert path.read_bytes() == before


async def test_an_aggregator_actor_will_not_start_from_a_damaged_journal(tmp_path, open_local_bus):
    path = tmp_path / "aggregator.journal"
    offset = _damage(path, "8 bytes overwritten")
    before = path.read_bytes()
    actor = MapAggregator(open_local_bus("map-aggregator"), MapStore(GEOMETRY, Economy(emax=40.0)), lockstep=False,
                          journal=Journal(path))
    with pytest.raises(JournalDamaged, match=f"byte {offset}"):
        await asyncio.wait_for(actor.run(), 20)
    assert not actor.started.is_set() and path.read_bytes() == before


def test_a_complete_last_record_with_a_bad_checksum_is_damage_not_a_torn_tail(tmp_path):
    path = tmp_path / "aggregator.journal"
    offsets = _write_journal(path)
    data = bytearray(path.read_bytes())
    data[-3] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(JournalDamaged, match=f"byte {offsets[-1]} \\(bad body checksum\\)"):
        list(Journal(path).replay())
    assert path.read_bytes() == bytes(data)


@pytest.mark.parametrize("how", HOW)
def test_check_reports_the_records_and_the_damage(tmp_path, how, agora):
    path = tmp_path / "aggregator.journal"
    _write_journal(path)
    clean = agora("journal", "check", str(path))
    assert clean.returncode == 0, clean.stderr
    assert f"{RECORDS} records, ticks 0 to {RECORDS - 1}, robots r1, r2, r3" in clean.stdout
    assert "no damage" in clean.stdout

    offset = _damage(path, how)
    kind = "bad body checksum" if how == "8 bytes overwritten" else "bad header checksum"
    damaged = agora("journal", "check", str(path))
    assert damaged.returncode == 1, damaged.stderr
    assert f"{RECORDS - 1} records" in damaged.stdout
    assert f"damaged at byte {offset}: {kind}" in damaged.stdout


@pytest.mark.parametrize("how", HOW)
async def test_recover_keeps_the_records_around_the_damage_and_a_restarted_aggregator_uses_them(
        tmp_path, how, open_local_bus, agora):
    path = tmp_path / "aggregator.journal"
    offset = _damage(path, how)
    damaged = path.read_bytes()
    proc = agora("journal", "recover", str(path))
    assert proc.returncode == 0, proc.stderr
    assert f"kept {RECORDS - 1} records" in proc.stdout and f"damaged at byte {offset}" in proc.stdout
    aside = tmp_path / "aggregator.journal.damaged-1"
    assert aside.read_bytes() == damaged and f"the original is {aside}" in proc.stdout

    survivors = [(i, s) for i, s in enumerate(SUBMISSIONS) if i != DAMAGED]
    replayed = [(e.tick, e.submission) for e in Journal(path).replay()]
    assert replayed == survivors  # every record before and after the damaged one, in order
    assert agora("journal", "check", str(path)).returncode == 0

    actor = MapAggregator(open_local_bus("map-aggregator"), MapStore(GEOMETRY, Economy(emax=40.0)), lockstep=False,
                          journal=Journal(path))
    task = asyncio.get_running_loop().create_task(actor.run())
    await asyncio.wait_for(actor.started.wait(), 20)
    robot = open_local_bus("r1")
    summary = await robot.ask(keys.MAP_SUMMARY, Ack(), expected=MapSummary, timeout_s=10)
    direct = _map_of(survivors)
    assert summary.map_sha256 == direct.map_sha256() and summary.accepted == RECORDS - 1
    later = SUBMISSIONS[DAMAGED + 3]  # a record after the damage: its robot holds the receipt, resends it
    receipt = await robot.ask(keys.map_submit(later.rid), later, expected=SubmissionReceipt, timeout_s=10)
    assert receipt.status == "accepted"
    again = await robot.ask(keys.MAP_SUMMARY, Ack(), expected=MapSummary, timeout_s=10)
    assert again.duplicates == 1 and again.revenue == summary.revenue  # kept, so not paid twice
    actor.stop()
    await asyncio.wait_for(task, 20)


def test_recovering_twice_keeps_both_originals(tmp_path, agora):
    path = tmp_path / "aggregator.journal"
    _damage(path, "8 bytes overwritten")
    assert agora("journal", "check", "--recover", str(path)).returncode == 0
    with path.open("ab") as f:
        f.write(b"\x00" * 32)  # garbage after the last record: damage, not a torn record
    assert agora("journal", "check", str(path)).returncode == 1
    assert agora("journal", "recover", str(path)).returncode == 0
    assert (tmp_path / "aggregator.journal.damaged-1").exists()
    assert (tmp_path / "aggregator.journal.damaged-2").exists()
    assert len(list(Journal(path).replay())) == RECORDS - 1


def test_a_torn_header_is_dropped_and_appends_follow_the_last_whole_record(tmp_path):
    path = tmp_path / "aggregator.journal"
    _write_journal(path)
    whole = path.read_bytes()
    path.write_bytes(whole + encode_record(JournalEntry(tick=99, submission=SUBMISSIONS[0]))[:9])
    journal = Journal(path)
    assert len(list(journal.replay())) == RECORDS and path.read_bytes() == whole
    journal.append(JournalEntry(tick=RECORDS, submission=_submission(RECORDS)))
    journal.close()
    assert [e.tick for e in Journal(path).replay()][-2:] == [RECORDS - 1, RECORDS]


def test_a_file_without_a_journal_header_is_refused_and_never_rewritten(tmp_path, agora):
    path = tmp_path / "aggregator.journal"
    _write_journal(path)
    newer = bytearray(path.read_bytes())
    newer[8:12] = struct.pack(">I", 2)  # a format this agora does not read
    path.write_bytes(bytes(newer))
    with pytest.raises(JournalDamaged, match="byte 0 \\(format version 2; this agora reads 1\\)"):
        list(Journal(path).replay())
    proc = agora("journal", "recover", str(path))
    assert proc.returncode == 1 and "format version 2" in proc.stderr
    assert path.read_bytes() == bytes(newer) and not (tmp_path / "aggregator.journal.damaged-1").exists()


def test_a_crash_while_the_file_header_was_written_leaves_an_empty_journal(tmp_path):
    path = tmp_path / "aggregator.journal"
    path.write_bytes(b"AGORA")
    journal = Journal(path)
    assert list(journal.replay()) == [] and path.read_bytes() == b""
    journal.append(JournalEntry(tick=0, submission=SUBMISSIONS[0]))
    journal.close()
    assert [e.submission for e in Journal(path).replay()] == [SUBMISSIONS[0]]
