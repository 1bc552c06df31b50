"""The Map Aggregator's durable log: append-only, length-prefixed msgpack records.

Every submission the aggregator decides on (accepted or refused) is appended
before its receipt can reach the robot; a restarted aggregator replays the log
through the same rules and so rebuilds exactly the map, receipts and revenue it
had. That includes updated submissions (5.2.3): what one wipes and takes back
depends only on the submissions before it, which replay in the same order.
A record cut short by a crash is detected and dropped on replay.
"""

from __future__ import annotations

import logging
import os
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

from agora.schemas import SchemaError, decode, encode
from agora.schemas.codec import message, spec
from agora.schemas.mapping import LocalMapSubmission

log = logging.getLogger(__name__)
_HEADER = struct.Struct(">I")


@message
@dataclass(frozen=True)
class JournalEntry:
    """One decided submission and the tick it was committed at."""

    tick: int = spec("commit tick", lo=0)
    submission: LocalMapSubmission = spec("the submission as received")


class Journal:
    def __init__(self, path: Path, *, fsync: bool = False, fresh: bool = False) -> None:
        """fresh: start a new log (a new mission), discarding an old one at the same path."""
        self.path = Path(path)
        self.fsync = fsync
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if fresh:
            self.path.unlink(missing_ok=True)
        self._file: BinaryIO | None = None

    def replay(self) -> Iterator[JournalEntry]:
        """The entries in order; a torn last record is cut off the file."""
        if not self.path.exists():
            return
        data = self.path.read_bytes()
        offset = 0
        while offset < len(data):
            if offset + _HEADER.size > len(data):
                break
            (length,) = _HEADER.unpack_from(data, offset)
            end = offset + _HEADER.size + length
            if end > len(data):
                break
            try:
                entry = decode(data[offset + _HEADER.size:end], JournalEntry)
            except SchemaError as exc:
                log.error("journal %s: bad record at byte %d (%s); ignoring the rest", self.path, offset, exc)
                break
            yield entry
            offset = end
        if offset < len(data):
            log.warning("journal %s: dropping a torn record of %d bytes at the end", self.path, len(data) - offset)
            with self.path.open("r+b") as f:
                f.truncate(offset)

    def append(self, entry: JournalEntry) -> None:
        if self._file is None:
            self._file = self.path.open("ab")
        body = encode(entry)
        self._file.write(_HEADER.pack(len(body)) + body)
        self._file.flush()
        if self.fsync:
            os.fsync(self._file.fileno())

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None
