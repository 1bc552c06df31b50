"""The uint8 cell encoding and merge rules of 2.2.4."""

import numpy as np
import pytest

from agora.robot_core.cells import (
    UNDETERMINED,
    UNMAPPED,
    decode_error,
    encode_cells,
    error_level,
    is_free,
    is_mapped,
    is_occupied,
    merge_cells,
)

EMAX = 20.0
ALL = np.arange(256, dtype=np.uint8)


def grid(text: str, *, level: int) -> np.ndarray:
    """'.' free, '#' occupied (both at level), '?' unmapped, '!' undetermined."""
    rows = [row.strip() for row in text.strip().splitlines()]
    table = {".": 128 + level, "#": level, "?": UNMAPPED, "!": UNDETERMINED}
    return np.array([[table[ch] for ch in row] for row in rows], dtype=np.uint8)


def test_every_value_has_exactly_one_class():
    classes = np.stack([is_occupied(ALL), is_free(ALL), ALL == UNMAPPED, ALL == UNDETERMINED])
    np.testing.assert_array_equal(classes.sum(axis=0), np.ones(256))
    assert is_occupied(ALL).sum() == 127 and is_free(ALL).sum() == 127
    np.testing.assert_array_equal(is_mapped(ALL), is_occupied(ALL) | is_free(ALL))


def test_every_value_decodes_and_reencodes_to_itself():
    mapped = ALL[is_mapped(ALL)]
    again = encode_cells(is_occupied(mapped), decode_error(mapped, error_scale=EMAX), error_scale=EMAX)
    np.testing.assert_array_equal(again, mapped)
    unmapped = ALL[~is_mapped(ALL)]
    np.testing.assert_array_equal(error_level(unmapped), [-1, -1])
    assert np.all(np.isnan(decode_error(unmapped, error_scale=EMAX)))


@pytest.mark.parametrize("occupied", [True, False])
def test_every_level_round_trips(occupied):
    levels = np.arange(127)
    errors = levels / 126 * EMAX
    values = encode_cells(np.full(127, occupied), errors, error_scale=EMAX)
    assert values.dtype == np.uint8
    np.testing.assert_array_equal(values, levels + (0 if occupied else 128))
    np.testing.assert_array_equal(error_level(values), levels)
    np.testing.assert_allclose(decode_error(values, error_scale=EMAX), errors)


def test_encoding_clips_and_accepts_scalars():
    assert int(encode_cells(True, 1000.0, error_scale=EMAX)) == 126  # above emax: worst level
    assert int(encode_cells(False, 1000.0, error_scale=EMAX)) == 254
    assert int(encode_cells(False, -1.0, error_scale=EMAX)) == 128
    assert int(encode_cells(False, EMAX / 2, error_scale=EMAX)) == 128 + 63
    assert int(error_level(200)) == 72 and bool(is_free(200)) and not bool(is_free(255))
    with pytest.raises(ValueError, match="error_scale"):
        encode_cells(True, 1.0, error_scale=0.0)


def test_merge_better_incoming_wins_and_is_reported():
    current = grid("""
        ..##
        ??..
        !!#.
    """, level=50)
    incoming = grid("""
        ##..
        ..??
        .#!?
    """, level=20)
    merged, improved = merge_cells(current, incoming)
    np.testing.assert_array_equal(merged, np.array([
        [20, 20, 148, 148],       # lower error overrides occupancy both ways
        [148, 148, 178, 178],     # unmapped incoming never erases
        [148, 20, 50, 178],       # mapped beats undetermined; undetermined keeps mapped
    ], dtype=np.uint8))
    np.testing.assert_array_equal(improved, [
        [True, True, True, True],
        [True, True, False, False],
        [True, True, False, False],
    ])


def test_merge_worse_or_equal_incoming_loses():
    current = grid("..##", level=30)
    for level in (30, 90):
        merged, improved = merge_cells(current, grid("##..", level=level))
        np.testing.assert_array_equal(merged, current)
        assert not improved.any()


def test_merge_undetermined_fills_only_unmapped_and_is_no_improvement():
    current = grid("?.#!", level=10)
    merged, improved = merge_cells(current, grid("!!!!", level=0))
    np.testing.assert_array_equal(merged, grid("!.#!", level=10))
    assert not improved.any()
    with pytest.raises(ValueError, match="shape"):
        merge_cells(current, grid("..", level=0))
