"""The uint8 occupancy-cell encoding with localisation error (thesis 2.2.4).

Instead of an occupancy probability, each cell stores a binary occupancy and
the (scaled) localisation error of the pose the data was captured from:

* ``UNMAPPED = 127``: nothing known yet (the initial value of every cell);
* ``UNDETERMINED = 255``: seen, but occupancy could not be determined;
* occupied: ``level`` in 0..126;
* free: ``128 + level`` in 128..254;

where ``level = round(error / error_scale * 126)`` clipped to [0, 126], error
being the error magnitude [cells²] and error_scale the mission's emax.
Lower levels are better data: merging keeps the lowest-error observation.
All functions are vectorised and also accept scalars.
"""

from __future__ import annotations

import numpy as np

UNMAPPED = 127
UNDETERMINED = 255
MAX_LEVEL = 126
FREE_BASE = 128


def _as_cells(values: np.ndarray | int) -> np.ndarray:
    cells = np.asarray(values)
    if cells.dtype != np.uint8:
        if cells.size and (cells.min() < 0 or cells.max() > 255):
            raise ValueError("cell values must lie in 0..255")
        cells = cells.astype(np.uint8)
    return cells


def encode_cells(
    occupied: np.ndarray | bool, error: float | np.ndarray, *, error_scale: float
) -> np.ndarray:
    """Encode occupancy and error into cell values (uint8).

    occupied: True where a cell is occupied, False where free.
    error: error magnitude [cells²], a scalar or an array broadcastable to occupied.
    error_scale: the error [cells²] that maps to the top level 126 (the mission's
        emax); larger errors are clipped to 126, negative ones to 0.
    """
    if not error_scale > 0:
        raise ValueError(f"error_scale must be > 0, got {error_scale}")
    err = np.asarray(error, dtype=np.float64)
    if not np.all(np.isfinite(err)):
        raise ValueError("error must be finite")
    level = np.clip(np.rint(err / error_scale * MAX_LEVEL), 0, MAX_LEVEL).astype(np.uint8)
    occ = np.asarray(occupied, dtype=bool)
    return np.where(occ, level, level + np.uint8(FREE_BASE)).astype(np.uint8)


def is_occupied(values: np.ndarray | int) -> np.ndarray:
    """True where a cell is mapped as occupied (0..126)."""
    return _as_cells(values) < UNMAPPED


def is_free(values: np.ndarray | int) -> np.ndarray:
    """True where a cell is mapped as free (128..254)."""
    cells = _as_cells(values)
    free: np.ndarray = (cells >= FREE_BASE) & (cells != UNDETERMINED)
    return free


def is_mapped(values: np.ndarray | int) -> np.ndarray:
    """True where a cell is mapped, occupied or free (not unmapped, not undetermined)."""
    cells = _as_cells(values)
    mapped: np.ndarray = (cells != UNMAPPED) & (cells != UNDETERMINED)
    return mapped


def error_level(values: np.ndarray | int) -> np.ndarray:
    """The error level 0..126 of each cell (int16), -1 where unmapped or undetermined."""
    cells = _as_cells(values).astype(np.int16)
    level = np.where(cells >= FREE_BASE, cells - FREE_BASE, cells)
    return np.where(is_mapped(values), level, -1).astype(np.int16)


def decode_error(values: np.ndarray | int, *, error_scale: float) -> np.ndarray:
    """The error magnitude [cells²] of each cell, nan where not mapped.

    Exact to the encoding's granularity of error_scale / 126.
    """
    level = error_level(values)
    return np.where(level >= 0, level.astype(np.float64) / MAX_LEVEL * error_scale, np.nan)


def merge_cells(current: np.ndarray, incoming: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Merge incoming cells into current ones, keeping the lower-error data.

    Incoming wins where it is mapped and current is unmapped or undetermined, or
    where incoming's error level is strictly lower (at equal levels current is
    kept). An UNDETERMINED incoming cell only fills an UNMAPPED one and never
    counts as an improvement.
    Returns ``(merged, improved)``: a new uint8 grid, and the bool mask of cells
    where incoming improved on current.
    """
    cur = _as_cells(current)
    inc = _as_cells(incoming)
    if cur.shape != inc.shape:
        raise ValueError(f"shape mismatch: current {cur.shape}, incoming {inc.shape}")
    cur_level = error_level(cur)
    inc_level = error_level(inc)
    improved = (inc_level >= 0) & ((cur_level < 0) | (inc_level < cur_level))
    fills = (inc == UNDETERMINED) & (cur == UNMAPPED)
    merged = np.where(improved | fills, inc, cur).astype(np.uint8)
    return merged, improved
