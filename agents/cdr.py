"""Little-endian CDR, the wire encoding of ROS 2 messages, for the few message types a mission bag writes.

A ROS 2 message is a 4-byte encapsulation header (``00 01 00 00``: plain CDR,
little-endian) and then its fields in order, each primitive aligned to its own
size counted from the end of that header; a string is a uint32 length that
counts a closing NUL, the bytes and the NUL; a sequence is a uint32 count and
its elements; a fixed array has no count. Writing bytes ourselves lets an
``int8[]`` of a quarter of a million cells go in as one ``tobytes()`` rather
than element by element (mcap-ros2-support's encoder takes about 0.3 s of CPU
for a 504 x 504 map).
"""

from __future__ import annotations

import struct

import numpy as np

ENCAPSULATION = b"\x00\x01\x00\x00"


class CdrWriter:
    """Appends fields; ``bytes()`` is the whole message, header included."""

    def __init__(self) -> None:
        self._body = bytearray()

    def _align(self, size: int) -> None:
        self._body.extend(b"\x00" * (-len(self._body) % size))

    def _put(self, fmt: str, size: int, value: float | int) -> CdrWriter:
        self._align(size)
        self._body.extend(struct.pack("<" + fmt, value))
        return self

    def int32(self, value: int) -> CdrWriter:
        return self._put("i", 4, value)

    def uint32(self, value: int) -> CdrWriter:
        return self._put("I", 4, value)

    def float32(self, value: float) -> CdrWriter:
        return self._put("f", 4, value)

    def float64(self, value: float) -> CdrWriter:
        return self._put("d", 8, value)

    def float64s(self, values: list[float] | np.ndarray) -> CdrWriter:
        """A fixed-size float64 array (no count)."""
        self._align(8)
        self._body.extend(np.asarray(values, dtype="<f8").tobytes())
        return self

    def string(self, text: str) -> CdrWriter:
        data = text.encode("utf-8") + b"\x00"
        self.uint32(len(data))
        self._body.extend(data)
        return self

    def int8_sequence(self, values: np.ndarray) -> CdrWriter:
        data = np.ascontiguousarray(values, dtype=np.int8).tobytes()
        self.uint32(len(data))
        self._body.extend(data)
        return self

    def __bytes__(self) -> bytes:
        return ENCAPSULATION + bytes(self._body)
