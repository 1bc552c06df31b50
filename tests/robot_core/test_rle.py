"""Run-length compression of local maps (2.2.4)."""

import numpy as np
import pytest

from agora.robot_core.cells import UNMAPPED, encode_cells
from agora.robot_core.rle import compress, compression_ratio, decompress


@pytest.mark.parametrize("seed", range(5))
def test_round_trip_random_grids(seed):
    rng = np.random.default_rng(seed)
    shape = (int(rng.integers(1, 100)), int(rng.integers(1, 100)))
    # few distinct values so that runs of every length appear, also over 255
    palette = rng.integers(0, 256, size=int(rng.integers(1, 4)), dtype=np.uint8)
    g = palette[rng.integers(0, palette.size, size=shape)]
    g[:, : shape[1] // 2] = palette[0]
    assert np.array_equal(decompress(compress(g), shape=shape), g)
    full = rng.integers(0, 256, size=(84, 84), dtype=np.uint8)
    assert np.array_equal(decompress(compress(full), shape=full.shape), full)


def test_all_same_grid_is_tiny():
    g = np.full((84, 84), UNMAPPED, dtype=np.uint8)
    data = compress(g)
    assert len(data) == 2 * 28  # 7056 = 27 * 255 + 171
    assert data[:2] == bytes([255, UNMAPPED]) and data[-2:] == bytes([171, UNMAPPED])
    assert np.array_equal(decompress(data, shape=(84, 84)), g)


def test_alternating_worst_case_doubles():
    g = (np.arange(84 * 84) % 2 * 255).astype(np.uint8).reshape(84, 84)  # no run longer than 1
    data = compress(g)
    assert len(data) == 2 * g.size
    assert compression_ratio(g) == pytest.approx(-1.0)
    assert np.array_equal(decompress(data, shape=g.shape), g)


@pytest.mark.parametrize(
    ("data", "message"),
    [(b"\x05\x7f\x03", "odd"), (b"\x05\x7f", "add up"), (b"\xff\x7f" * 30, "add up"),
     (b"\x00\x7f" + b"\xff\x7f" * 27 + b"\xab\x7f", "zero")],
)
def test_malformed_data_raises(data, message):
    with pytest.raises(ValueError, match=message):
        decompress(data, shape=(84, 84))


def test_realistic_local_map_compresses_like_the_thesis():
    g = np.full((84, 84), UNMAPPED, dtype=np.uint8)
    g[30:44, 20:34] = encode_cells(False, 2.0, error_scale=20.0)   # a scanned patch
    g[44:58, 22:36] = encode_cells(False, 3.5, error_scale=20.0)   # the next capture
    g[50:52, 22:36] = encode_cells(True, 3.5, error_scale=20.0)    # a wall in it
    g[10:20, 60:75] = encode_cells(False, 6.0, error_scale=20.0)
    g[15, 65] = 255
    assert compression_ratio(g) > 0.85
    assert np.array_equal(decompress(compress(g), shape=g.shape), g)
