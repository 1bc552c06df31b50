"""Run-length compression of local maps (thesis 2.2.4, MapProcessingCore.compressLocalMap).

Format: a sequence of ``(count, value)`` byte pairs, count in 1..255, over the
row-major flattened uint8 grid. Local maps are mostly runs of UNMAPPED or of
one error level, so an 84x84 map (7056 bytes) shrinks to a few hundred bytes
(the thesis reports 507 bytes on average, 93 %).
"""

from __future__ import annotations

import numpy as np

MAX_RUN = 255


def compress(grid: np.ndarray) -> bytes:
    """Run-length encode a uint8 grid (row-major) as ``(count, value)`` pairs."""
    cells = np.asarray(grid)
    if cells.dtype != np.uint8:
        raise ValueError(f"grid must be uint8, got {cells.dtype}")
    flat = cells.ravel()
    if flat.size == 0:
        return b""
    starts = np.concatenate(([0], np.flatnonzero(np.diff(flat)) + 1))
    lengths = np.diff(np.append(starts, flat.size))
    values = flat[starts]
    # Runs longer than 255 become ceil(length / 255) pairs: full ones, then the rest.
    pieces = (lengths + MAX_RUN - 1) // MAX_RUN
    first_piece = np.repeat(np.cumsum(pieces) - pieces, pieces)
    piece_no = np.arange(int(pieces.sum())) - first_piece
    counts = np.minimum(MAX_RUN, np.repeat(lengths, pieces) - piece_no * MAX_RUN)
    out = np.empty(2 * counts.size, dtype=np.uint8)
    out[0::2] = counts
    out[1::2] = np.repeat(values, pieces)
    return out.tobytes()


def decompress(data: bytes, *, shape: tuple[int, int]) -> np.ndarray:
    """Decode ``(count, value)`` pairs into a new uint8 grid of the given shape [cells].

    Raises ValueError if the data has odd length, holds a zero count, or its
    counts do not add up to the number of cells in shape.
    """
    raw = np.frombuffer(bytes(data), dtype=np.uint8)
    if raw.size % 2:
        raise ValueError(f"RLE data must be (count, value) pairs; got an odd length {raw.size}")
    counts = raw[0::2]
    if np.any(counts == 0):
        raise ValueError("RLE data holds a zero run count (counts must be 1..255)")
    expected = int(np.prod(shape))
    total = int(counts.sum(dtype=np.int64))
    if total != expected:
        raise ValueError(
            f"RLE counts add up to {total} cells but shape {tuple(shape)} needs {expected}"
        )
    return np.repeat(raw[1::2], counts).reshape(shape)


def compression_ratio(grid: np.ndarray) -> float:
    """Fraction of bytes saved by compress: ``1 - len(compress(grid)) / grid.size``."""
    return 1.0 - len(compress(grid)) / np.asarray(grid).size
