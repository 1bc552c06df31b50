"""The Map Aggregator's durable log: append-only, checksummed msgpack records (3.2.2).

Every submission the aggregator decides on (accepted or refused) is appended
before its receipt can reach the robot; a restarted aggregator replays the log
through the same rules and so rebuilds exactly the map, receipts and revenue it
had. That includes updated submissions (5.2.3): what one wipes and takes back
depends only on the submissions before it, which replay in the same order.

File format (version 1, all integers big-endian)::

    file header   8 bytes  b"AGORAJNL"
                  4 bytes  format version (1)
    record        4 bytes  b"AJR\\x01"           marker, where a record starts
                  4 bytes  body length [bytes]
                  4 bytes  CRC-32 of the body
                  4 bytes  CRC-32 of the 12 bytes above
                  n bytes  body: a msgpack JournalEntry

The header checksum is what tells a damaged length from a torn tail: a length
header overwritten with 2**31 fails its CRC and is damage, whereas a record cut
short by a crash has an intact header (or less than a header, starting like a
marker) and simply ends at the end of the file.

Replay (:meth:`Journal.replay`) accepts only that: an incomplete *last* record
is dropped (and cut off the file, so appends follow the last whole record).
Anything else that is not an intact record (a bad marker, either checksum, an
absurd length, a body that does not decode, an unknown format version, bytes
after the last record that do not begin a record, zeros included) raises
:class:`JournalDamaged` naming the file and the byte offset, and leaves the file
as it is. :func:`scan` reports every intact record and every damaged stretch
(it resynchronises on the next marker whose header and body check out);
:func:`recover` writes the intact records back in place and keeps the original
beside it as ``FILE.damaged-N`` (it refuses a file without a format-1 header: that
is no journal of this agora's to rewrite). Records after a dropped one replay through
the same rules without it, so their receipts can differ from the ones first sent
where they depended on it (an update of a dropped submission, say). ``agora journal check|recover`` drive both.
"""

from __future__ import annotations

import logging
import os
import shutil
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

from agora.schemas import MAX_PAYLOAD_BYTES, SchemaError, decode, encode
from agora.schemas.codec import message, spec
from agora.schemas.mapping import LocalMapSubmission

log = logging.getLogger(__name__)

FORMAT_VERSION = 1
FILE_MAGIC = b"AGORAJNL"
RECORD_MAGIC = b"AJR\x01"
_FILE_HEADER = struct.Struct(">8sI")
_RECORD_HEADER = struct.Struct(">4sIII")  # marker, body length, body CRC, header CRC (of the first 12 bytes)
FILE_HEADER = _FILE_HEADER.pack(FILE_MAGIC, FORMAT_VERSION)
MAX_RECORD_BYTES = MAX_PAYLOAD_BYTES + 1024
"""A body longer than this is damage: no submission the bus accepts encodes to more (plus the tick)."""


@message
@dataclass(frozen=True)
class JournalEntry:
    """One decided submission and the tick it was committed at."""

    tick: int = spec("commit tick", lo=0)
    submission: LocalMapSubmission = spec("the submission as received")


@dataclass(frozen=True)
class Damage:
    """A stretch of the file that holds no intact record."""

    offset: int
    """Where the stretch starts [bytes from the start of the file]."""
    length: int
    """Its size [bytes]: up to the next intact record, or to the end of the file."""
    kind: str
    """What was wrong at ``offset`` (bad marker, bad header checksum, ...)."""


@dataclass
class JournalScan:
    """What a journal file holds: its intact records, its damage and a torn tail if any."""

    size: int
    records: list[tuple[int, int, JournalEntry]] = field(default_factory=list)
    """(offset, end offset, entry) of every intact record, in file order."""
    damage: list[Damage] = field(default_factory=list)
    torn_tail: int | None = None
    """Offset of an incomplete last record (what a crash during an append leaves), None if there is none."""


class NotAJournal(ValueError):
    """The file does not start with a format-1 journal header: recover() will not rewrite it."""


class JournalDamaged(Exception):
    """The journal holds a damaged record before its end: the aggregator must not start from it."""

    def __init__(self, path: Path, damage: Damage, *, more: int = 0) -> None:
        self.path = Path(path)
        self.damage = damage
        others = f" and {more} more damaged stretch{'es' if more > 1 else ''}" if more else ""
        super().__init__(f"journal {self.path}: damaged at byte {damage.offset} ({damage.kind}){others}; "
                         f"left untouched: see 'agora journal check {self.path}' and 'agora journal recover'")


def _crc(data: bytes | memoryview) -> int:
    return zlib.crc32(data) & 0xFFFFFFFF


def encode_record(entry: JournalEntry) -> bytes:
    """One record: header (marker, length, body CRC, header CRC) and body."""
    body = encode(entry)
    head = struct.pack(">4sII", RECORD_MAGIC, len(body), _crc(body))
    return head + struct.pack(">I", _crc(head)) + body


def _read_record(data: bytes, offset: int) -> tuple[str, JournalEntry | None, int]:
    """("ok", entry, end), ("torn", None, len(data)) or (kind of damage, None, offset)."""
    rest = len(data) - offset
    if rest < _RECORD_HEADER.size:
        start = data[offset:offset + min(rest, len(RECORD_MAGIC))]
        return ("torn", None, len(data)) if RECORD_MAGIC.startswith(start) else ("bad record marker", None, offset)
    marker, length, body_crc, head_crc = _RECORD_HEADER.unpack_from(data, offset)
    if marker != RECORD_MAGIC:
        return "bad record marker", None, offset
    if _crc(memoryview(data)[offset:offset + 12]) != head_crc:
        return "bad header checksum", None, offset
    if length > MAX_RECORD_BYTES:
        return f"record length {length} out of range", None, offset
    start, end = offset + _RECORD_HEADER.size, offset + _RECORD_HEADER.size + length
    if end > len(data):
        return "torn", None, len(data)
    body = data[start:end]
    if _crc(body) != body_crc:
        return "bad body checksum", None, offset
    try:
        return "ok", decode(body, JournalEntry), end
    except SchemaError as exc:
        return f"undecodable record: {exc}", None, offset


def _resync(data: bytes, start: int) -> int:
    """The offset of the next intact record at or after ``start``, else the end of the data."""
    at = data.find(RECORD_MAGIC, start)
    while at >= 0:
        if _read_record(data, at)[0] == "ok":
            return at
        at = data.find(RECORD_MAGIC, at + 1)
    return len(data)


def scan(data: bytes) -> JournalScan:
    """Every intact record of a journal's bytes, every damaged stretch, and a torn tail if any."""
    result = JournalScan(size=len(data))
    if not data:
        return result
    if len(data) < _FILE_HEADER.size:
        if FILE_HEADER.startswith(data):
            result.torn_tail = 0  # a crash while the file was being created
        else:
            result.damage.append(Damage(0, len(data), "not an agora journal (no file header)"))
        return result
    magic, version = _FILE_HEADER.unpack_from(data, 0)
    if magic != FILE_MAGIC:
        result.damage.append(Damage(0, len(data), "not an agora journal (no file header)"))
        return result
    if version != FORMAT_VERSION:
        result.damage.append(Damage(0, len(data), f"format version {version}; this agora reads {FORMAT_VERSION}"))
        return result
    offset = _FILE_HEADER.size
    while offset < len(data):
        status, entry, end = _read_record(data, offset)
        if status == "ok":
            assert entry is not None
            result.records.append((offset, end, entry))
            offset = end
        elif status == "torn":
            result.torn_tail = offset
            break
        else:
            following = _resync(data, offset + 1)
            result.damage.append(Damage(offset, following - offset, status))
            offset = following
    return result


def damaged_copy_path(path: Path) -> Path:
    """``FILE.damaged-N`` with the smallest N not taken."""
    n = 1
    while (aside := path.with_name(f"{path.name}.damaged-{n}")).exists():
        n += 1
    return aside


def recover(path: Path) -> tuple[JournalScan, Path | None]:
    """Rewrite ``path`` with its intact records only; the original is kept as ``FILE.damaged-N``.

    Returns the scan and where the original went (None: there was no damage, nothing was written).
    The new file replaces the old one atomically; the original is linked (or copied) aside first,
    so at no moment is there no journal at ``path``.
    """
    path = Path(path)
    data = path.read_bytes()
    result = scan(data)
    if not result.damage:
        return result, None
    if result.damage[0].offset == 0 and not data.startswith(FILE_HEADER):
        raise NotAJournal(f"{path}: {result.damage[0].kind}; left as it is")
    aside = damaged_copy_path(path)
    try:
        os.link(path, aside)
    except OSError:
        shutil.copy2(path, aside)
    tmp = path.with_name(f"{path.name}.recovering")
    with tmp.open("wb") as f:
        f.write(FILE_HEADER)
        for start, end, _ in result.records:
            f.write(data[start:end])
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    return result, aside


class Journal:
    def __init__(self, path: Path, *, fsync: bool = False, fresh: bool = False) -> None:
        """fresh: start a new log (a new mission), discarding an old one at the same path."""
        self.path = Path(path)
        self.fsync = fsync
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if fresh:
            self.path.unlink(missing_ok=True)
        self._file: BinaryIO | None = None

    def check(self) -> JournalScan:
        """The file's records and a torn tail; raises JournalDamaged (changing nothing) if it is damaged."""
        result = scan(self.path.read_bytes()) if self.path.exists() else JournalScan(size=0)
        if result.damage:
            raise JournalDamaged(self.path, result.damage[0], more=len(result.damage) - 1)
        return result

    def replay(self) -> Iterator[JournalEntry]:
        """The entries in order, once the whole file has checked out; a torn last record is cut off the file."""
        result = self.check()
        if result.torn_tail is not None:
            log.warning("journal %s: dropping a torn record of %d bytes at the end", self.path,
                        result.size - result.torn_tail)
            with self.path.open("r+b") as f:
                f.truncate(result.torn_tail)
        for _, _, entry in result.records:
            yield entry

    def append(self, entry: JournalEntry) -> None:
        if self._file is None:
            self._file = self.path.open("ab")
            if self._file.tell() == 0:
                self._file.write(FILE_HEADER)
        self._file.write(encode_record(entry))
        self._file.flush()
        if self.fsync:
            os.fsync(self._file.fileno())

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None
